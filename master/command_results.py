"""What the slave made of each command: accepted, done, refused or aborted (wire v3).

Every state report carries the result of the last command the slave consumed (``cr``)
and, when it was not carried out, why (``cw``; PROTOCOL.md §6). :class:`CommandResults`
watches the triple (``ca``, ``cr``, ``cw``) and turns each change into a
:class:`CommandOutcome`: the master logs it (a refusal as a warning), the page shows a
refusal for :data:`NOTICE_S` seconds next to the mode pill, and the summary lists them.
It keeps no reference to the session: the caller passes what it knows (time, the
command name of a counter, the report's fields).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from common.link import ABORT_REASONS, REFUSAL_REASONS, CommandResult

NOTICE_S: Final = 5.0
"""How long the page shows a refused or aborted command."""
MAX_KEPT: Final = 200
"""Outcomes kept for the summary (the counts by reason cover them all)."""


@dataclass(frozen=True)
class CommandOutcome:
    """One result the slave reported for command ``counter``."""

    t_s: float
    counter: int
    command: str
    result: CommandResult
    reason: str = ""
    by: str = "slave"
    """Who decided: "slave" (the wire's ``cr``/``cw``), or "master" (its own guards:
    a disarm with the virtual drone in the air is never sent; ``reason`` is then prose)."""

    @property
    def failed(self) -> bool:
        """Refused or aborted: the pilot must be told."""
        return self.result in (CommandResult.REFUSED, CommandResult.ABORTED)

    def sentence(self) -> str:
        """For the log and the page: ``disarm refused: flying (… land first)``."""
        if not self.failed:
            return f"{self.command} {self.result.value}"
        if self.by == "master":
            return f"{self.command} {self.result.value}: {self.reason}"
        table = REFUSAL_REASONS if self.result is CommandResult.REFUSED else ABORT_REASONS
        why = table.get(self.reason, "")
        return (f"{self.command} {self.result.value}: {self.reason}"
                + (f" ({why})" if why else ""))

    def as_dict(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "counter": self.counter, "command": self.command,
                "result": self.result.value, "reason": self.reason, "by": self.by}


class CommandResults:
    """The results the slave reported, one :class:`CommandOutcome` per change."""

    def __init__(self, notice_s: float = NOTICE_S) -> None:
        self.notice_s = notice_s
        self._last: tuple[int, CommandResult, str] = (0, CommandResult.NONE, "")
        self._latest_failure: CommandOutcome | None = None
        self.outcomes: list[CommandOutcome] = []
        self.failures: Counter[str] = Counter()

    def observe(self, t_s: float, name_of: Callable[[int], str], ack: int,
                result: CommandResult, reason: str) -> CommandOutcome | None:
        """The report's (``ca``, ``cr``, ``cw``); a new outcome when it changed
        (``name_of``: the command issued with a counter, looked up only then)."""
        key = (ack, result, reason)
        if key == self._last:
            return None
        self._last = key
        if ack == 0 or result is CommandResult.NONE:
            return None  # nothing consumed yet (a slave that restarted starts here)
        out = CommandOutcome(t_s, ack, name_of(ack), result, reason)
        if len(self.outcomes) < MAX_KEPT:
            self.outcomes.append(out)
        if out.failed:
            self.failures[f"{result.value}: {reason}"] += 1
            self._latest_failure = out
        elif self._latest_failure is not None and self._latest_failure.by == "slave" \
                and ack > self._latest_failure.counter:
            self._latest_failure = None  # a later command went through: old news
        return out

    def refused_here(self, t_s: float, command: str, why: str) -> CommandOutcome:
        """The master's own refusal of a pilot's command (never sent to the slave)."""
        out = CommandOutcome(t_s, 0, command, CommandResult.REFUSED, why, by="master")
        if len(self.outcomes) < MAX_KEPT:
            self.outcomes.append(out)
        self.failures[f"refused by the master: {command}"] += 1
        self._latest_failure = out
        return out

    def notice(self, t_s: float) -> CommandOutcome | None:
        """The refusal (or abort) to show now: the latest, for ``notice_s`` seconds."""
        f = self._latest_failure
        if f is None or t_s - f.t_s > self.notice_s:
            return None
        return f

    def summary(self) -> dict[str, Any]:
        return {"command_results": [o.as_dict() for o in self.outcomes],
                "commands_refused": dict(self.failures)}
