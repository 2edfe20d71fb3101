"""Run the recipes of :mod:`tests.support.doc_commands` in their smoke form.

What a smoke form is, command by command, is decided by the rules the docs test passes in
(``tests/docs/test_doc_commands.py``, each rule with its reason); this module only runs:

* a **shell** recipe in one :class:`~tests.support.doc_shell.Terminal`, inside a network
  namespace of its own (only ``lo``), so the documented default ports never meet another
  run's. Background jobs are stopped when the recipe's last command has finished, and
  must exit 0 too;
* a **multi-host** recipe (``drone$``, ``laptop$``) with one namespace per host on one
  bridge, each host holding the address its own commands name (``--slave-host`` on the
  slave, ``--master-host`` on the master, ``--listen`` on the router): the commands run as
  written. The master is the foreground command; every other host's runs in the
  background, started first;
* a **synopsis** or **mention** as its ``--help`` (every flag it shows must be in the help)
  or, for ``make``, as ``make -n``.

The recipes of a block with a multi-host recipe run in order and share a home directory
(the key made "once, on the laptop" is there for the next paragraph); each home starts
with a link key in ``~/.config/quadtele/link.key``, as the two-host section leaves it.
"""

from __future__ import annotations

import os
import re
import secrets
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from lab.netlab import iproute, netns
from tests.support.doc_commands import Command, Recipe, flags
from tests.support.doc_shell import Terminal

__all__ = ["Outcome", "Plan", "Smoke", "run_all"]

FOREGROUND_TIMEOUT_S = 120.0
#: One smoke command at most: make test runs this at idle priority beside the flights,
#: where `make margins-lmi QUICK=1` once took more than 60 s.
PLAN_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class Plan:
    """How one shown command runs here: ``text`` in the shell, and what counts as a pass."""

    text: str
    reason: str = ""  # why the smoke form differs from what the docs show
    expect_rc: int = 0
    expect_output: str = ""  # a phrase the output must contain (with expect_rc ≠ 0)
    help_flags: tuple[str, ...] = ()  # --help: each of these must be in the output


ALL_KINDS = frozenset({"shell", "synopsis", "mention"})


@dataclass(frozen=True)
class Smoke:
    """A rule: commands of ``kinds`` matching ``pattern`` run as ``plan(text)``; ``{work}``
    in the plan's text is a scratch directory of the run."""

    pattern: re.Pattern[str]
    plan: Callable[[str], Plan]
    kinds: frozenset[str] = frozenset({"shell", "synopsis"})


@dataclass(frozen=True)
class Outcome:
    command: Command
    kind: str
    plan: Plan | None
    rc: int | None
    seconds: float
    ok: bool
    detail: str = ""

    def row(self) -> str:
        text = self.command.text
        shown = text if len(text) <= 70 else text[:67] + "..."
        status = "SKIP" if self.plan is None else ("ok" if self.ok else "FAIL")
        host = f"{self.command.host}$ " if self.command.host else ""
        line = (f"{status:4s} {self.seconds:5.1f}s {self.command.where:26s} {self.kind:8s} "
                f"{host}{shown}")
        if self.plan is not None and self.plan.text != self.command.text:
            line += f"\n{'':39s}ran: {self.plan.text}"
            if self.plan.reason:
                line += f"\n{'':39s}  ({self.plan.reason})"
        if self.plan is None:
            line += f"\n{'':39s}(marked in the docs: {self.command.skip})"
        if self.detail:
            line += "\n" + "\n".join(f"{'':39s}{d}" for d in self.detail.splitlines())
        return line


def plan_for(command: Command, kind: str, rules: Sequence[Smoke]) -> Plan | None:
    """The smoke plan of ``command``; None when the docs mark it as not runnable here."""
    if command.skip:
        return None
    text = command.text
    if kind == "synopsis" and "[" in text:
        return help_plan(text)
    for rule in rules:
        if kind in rule.kinds and rule.pattern.search(text):
            return rule.plan(text)
    if kind == "mention":
        return help_plan(text)
    return Plan(text)


def help_plan(text: str) -> Plan:
    """``make T`` → ``make -n T``; anything else → its program and subcommand with
    ``--help``, every flag shown required in the help."""
    words = text.split()
    if words[:2] == ["python", "-c"]:
        return Plan(text)  # a one-liner: runs as it is
    if words[0] == "make":
        target = words[1] if len(words) > 1 else ""
        return Plan(f"make -n {target}".strip(), "a mention: the target exists")
    if words[0] == "python" and len(words) > 2 and words[1] == "-m":
        head = words[:3]
        rest = words[3:]
    else:
        head, rest = words[:1], words[1:]
    if rest and re.fullmatch(r"[a-z][a-z-]*", rest[0]) and not rest[0].startswith("-"):
        head = [*head, rest[0]]  # a subcommand (quadtele run, netem check)
    return Plan(" ".join([*head, "--help"]), "a mention: its --help names every flag shown",
                help_flags=tuple(flags(text)))


def run_all(recipes: Sequence[Recipe], rules: Sequence[Smoke], root: Path, work: Path,
            env: dict[str, str], workers: int = 4) -> list[Outcome]:
    """Every recipe (the help checks once per distinct text), spread over ``workers``
    threads (a smoke flight takes less than half a core, and only its exit status is
    judged, so four run at once on two cores); outcomes in the docs' order."""
    work.mkdir(parents=True, exist_ok=True)
    if iproute.is_root():
        netns.remove_stale()  # what a killed run left behind
    seen: set[str] = set()
    blocks: dict[str, list[Recipe]] = {}
    singles: list[Recipe] = []
    for r in recipes:
        if r.kind == "shell":
            blocks.setdefault(r.block, []).append(r)
            seen.update(c.text for c in r.commands)
    for r in recipes:
        if r.kind != "shell" and r.commands[0].text not in seen:
            seen.add(r.commands[0].text)
            singles.append(r)
    order = {id(r): k for k, r in enumerate(recipes)}
    results: dict[int, list[Outcome]] = {}
    tags = iter("abcdefghijklmnopqrstuvwxyz")
    # A block with a multi-host recipe runs in order (its first paragraph may make what
    # the hosts need); the paragraphs of any other block are independent. The longest
    # units first, the one-line checks after them.
    units = [u for rs in blocks.values()
             for u in ([rs] if any(r.hosts for r in rs) else [[r] for r in rs])]
    jobs = sorted(((rs, next(tags)) for rs in units),
                  key=lambda job: -sum(len(r.commands) for r in job[0]))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        block_futures = [(pool.submit(_run_block, rs, t, rules, root, work, env), rs)
                         for rs, t in jobs]
        single_futures = [(pool.submit(_run_single, r, rules, root, work / f"single{k}", env), r)
                          for k, r in enumerate(singles)]
        for fut, rs in block_futures:
            for r, outs in zip(rs, fut.result(), strict=True):
                results[order[id(r)]] = outs
        for sfut, r in single_futures:
            results[order[id(r)]] = [sfut.result()]
    return [o for k in sorted(results) for o in results[k]]


def _run_single(recipe: Recipe, rules: Sequence[Smoke], root: Path, work: Path,
                env: dict[str, str]) -> Outcome:
    command = recipe.commands[0]
    plan = plan_for(command, recipe.kind, rules)
    if plan is None:
        return Outcome(command, recipe.kind, None, None, 0.0, True)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    try:
        res = subprocess.run(plan.text.replace("{work}", str(work)), shell=True, cwd=root,
                             env=env, capture_output=True, text=True,
                             timeout=PLAN_TIMEOUT_S)
        rc, out = res.returncode, res.stdout + res.stderr
    except subprocess.TimeoutExpired:
        rc, out = None, f"timed out after {PLAN_TIMEOUT_S:g} s"
    ok, detail = _judge(plan, rc, out)
    return Outcome(command, recipe.kind, plan, rc, time.monotonic() - t0, ok, detail)


def _judge(plan: Plan, rc: int | None, out: str) -> tuple[bool, str]:
    if rc is None:
        return False, "timed out"
    missing = [f for f in plan.help_flags if f not in out]
    if missing:
        return False, f"--help does not name {', '.join(missing)}"
    if rc != plan.expect_rc:
        tail = "\n".join(out.strip().splitlines()[-6:])
        return False, f"exit {rc}, expected {plan.expect_rc}\n{tail}"
    if plan.expect_output and plan.expect_output not in out:
        return False, f"output does not say {plan.expect_output!r}"
    return True, ""


def _run_block(recipes: list[Recipe], tag: str, rules: Sequence[Smoke], root: Path,
               work: Path, env: dict[str, str]) -> list[list[Outcome]]:
    home = work / f"home-{tag}"
    key = home / ".config" / "quadtele" / "link.key"
    key.parent.mkdir(parents=True, exist_ok=True)
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    block_env = {**env, "HOME": str(home)}
    out = []
    for k, r in enumerate(recipes):
        log = work / f"{tag}{k}.log"
        if r.hosts:
            out.append(_run_hosts(r, f"{tag}{k}", rules, root, block_env, log))
        else:
            with _solo_namespace(f"{tag}{k}") as ns:
                out.append(_run_shell(r, rules, root, block_env, log, ns))
    return out


def _run_shell(recipe: Recipe, rules: Sequence[Smoke], root: Path, env: dict[str, str],
               log: Path, ns: str | None) -> list[Outcome]:
    term = Terminal(log, env, root, ns)
    try:
        return _drive({None: term}, list(recipe.commands), recipe, rules, log)
    finally:
        term.close()


def _run_hosts(recipe: Recipe, tag: str, rules: Sequence[Smoke], root: Path,
               env: dict[str, str], log: Path) -> list[Outcome]:
    bed = netns.Bed(f"qtb{os.getpid()}{tag[0]}", hosts=recipe.hosts,
                    addresses=host_addresses(recipe))
    masters = [c for c in recipe.commands if _is_master(c.text)]
    servers = [replace(c, background=True) for c in recipe.commands if c not in masters]
    with netns.testbed(bed):
        terms: dict[str | None, Terminal] = {
            h: Terminal(log, env, root, bed.ns(h)) for h in recipe.hosts}
        try:
            return _drive(terms, [*servers, *masters], recipe, rules, log)
        finally:
            for t in terms.values():
                t.close()


def _is_master(text: str) -> bool:
    return bool(re.match(r"^((\.venv/bin/)?python -m master\b|quadtele run\b)", text))


def host_addresses(recipe: Recipe) -> tuple[tuple[str, str], ...]:
    """Each host's address from its own commands (``--slave-host`` of a slave,
    ``--master-host`` of a master, ``--listen`` of a router); a host that names none gets
    .201, .202, … in the first subnet the recipe names."""
    given: dict[str, str] = {}
    for c in recipe.commands:
        own = ("--master-host" if _is_master(c.text) else
               "--listen" if " router" in c.text else "--slave-host")
        m = re.search(rf"{own}[ =](\d+\.\d+\.\d+\.\d+)", c.text)
        if c.host and m:
            given.setdefault(c.host, m.group(1))
    subnets = re.findall(r"(\d+\.\d+\.\d+)\.\d+", " ".join(c.text for c in recipe.commands))
    spare = iter(range(201, 255))
    for h in recipe.hosts:
        if h not in given and subnets:
            given[h] = f"{subnets[0]}.{next(spare)}"
    return tuple(given.items())


def _drive(terms: dict[str | None, Terminal], commands: list[Command], recipe: Recipe,
           rules: Sequence[Smoke], log: Path) -> list[Outcome]:
    outcomes: list[Outcome | None] = [None] * len(commands)
    jobs: list[tuple[int, int, Terminal, Plan, float]] = []
    failed = False
    for k, c in enumerate(commands):
        plan = plan_for(c, recipe.kind, rules)
        if plan is None:
            outcomes[k] = Outcome(c, recipe.kind, None, None, 0.0, True)
            continue
        if failed:
            outcomes[k] = Outcome(c, recipe.kind, plan, None, 0.0, False,
                                  "not run: an earlier command of its recipe failed")
            continue
        term = terms[c.host]
        text = plan.text.replace("{work}", str(log.parent))
        t0 = time.monotonic()
        if c.background:
            pid = term.start(text)
            if pid is None:
                outcomes[k] = Outcome(c, recipe.kind, plan, None, 0.0, False, "did not start")
                failed = True
            else:
                jobs.append((k, pid, term, plan, t0))
                time.sleep(1.0)  # a server is listening before the next command
            continue
        rc = term.run(text, FOREGROUND_TIMEOUT_S)
        ok, detail = _judge(plan, rc, _tail(log))
        outcomes[k] = Outcome(c, recipe.kind, plan, rc, time.monotonic() - t0, ok,
                              "" if ok else f"{detail}\n(log: {log})")
        failed = failed or not ok
    for k, pid, term, plan, t0 in jobs:
        rc = term.stop(pid)
        ok = rc == 0
        detail = "" if ok else f"background job stopped with exit {rc} (log: {log})"
        outcomes[k] = Outcome(commands[k], recipe.kind, plan, rc, time.monotonic() - t0, ok,
                              detail)
    return [o for o in outcomes if o is not None]


def _tail(log: Path, n: int = 20_000) -> str:
    data = log.read_bytes()[-n:]
    return data.decode(errors="replace")


@contextmanager
def _solo_namespace(tag: str) -> Iterator[str | None]:
    """A namespace with only ``lo`` (None without root: the recipe runs on the host)."""
    if not iproute.is_root() or iproute.require_tools():
        yield None
        return
    name = f"qtb{os.getpid()}{tag[0]}-solo{tag[1:]}"
    iproute.sh(["ip", "netns", "add", name])
    try:
        iproute.sh(["ip", "-n", name, "link", "set", "lo", "up"])
        yield name
    finally:
        iproute.sh(["ip", "netns", "del", name], check=False)

