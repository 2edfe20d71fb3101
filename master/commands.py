"""The pilot's link commands and the counter that carries them (design §6).

:class:`CommandChannel` is the one place a command waits for the slave's
acknowledgement; the session has one, and a fleet one per vehicle.
"""

from __future__ import annotations

from collections import deque

from common.link import Command

LINK_COMMANDS = {"arm": Command.ARM, "takeoff": Command.TAKEOFF, "land": Command.LAND,
                 "hold": Command.HOLD, "disarm": Command.DISARM}
"""The operator's names of the commands a reference carries."""


class CommandChannel:
    """Pilot commands with a counter; the latest rides in every reference (design §6).

    A queued command goes out only once the slave has acknowledged the current one
    (its ``command_ack`` ≥ the counter; the slave acknowledges every command it sees,
    also those it ignores). The slave uses only the newest reference, so on a
    reordering link one early packet with the next command could otherwise overtake
    every packet of the current one, and the slave would skip it (seen: LAND lost
    behind DISARM under ``delay 100ms 20ms reorder 10%``). Until the first state report
    (no ack known yet) a queued command waits ``repeats`` packets instead.
    """

    def __init__(self, repeats: int) -> None:
        self.repeats = repeats
        self.command = Command.NONE
        self.counter = 0
        self._sent = 0
        self._queue: deque[Command] = deque()
        self.issued: list[tuple[int, str]] = []

    def push(self, cmd: Command) -> None:
        self._queue.append(cmd)

    def next(self, acked: int | None) -> tuple[Command, int]:
        """The (command, counter) of the next reference."""
        if acked is None:  # no state report yet: fall back to a fixed repeat count
            done = self._sent >= self.repeats
        else:
            done = self._sent > 0 and acked >= self.counter
        if self._queue and (self.counter == 0 or done):
            self.command = self._queue.popleft()
            self.counter += 1
            self._sent = 0
            self.issued.append((self.counter, self.command.value))
        self._sent += 1
        return self.command, self.counter

    def name_of(self, counter: int) -> str:
        """The command issued with ``counter`` (``command #n`` if not from here)."""
        for n, name in reversed(self.issued):
            if n == counter:
                return name
        return f"command #{counter}"

    @property
    def pending(self) -> int:
        return len(self._queue)
