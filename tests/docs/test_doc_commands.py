"""Every command the documentation shows runs, in a smoke form, and exits as it should.

The commands come out of README.md, PROTOCOL.md and docs/*.md
(:mod:`tests.support.doc_commands`: fenced ``sh`` blocks, command lines of other blocks,
inline mentions). :mod:`tests.support.doc_runner` runs them: shell recipes in a network
namespace of their own, multi-host recipes (``drone$``, ``laptop$``) across namespaces
that hold the very addresses the docs write, mentions and synopses as ``--help``.

The smoke form of each kind of command is below, next to its reason: headless, short,
bounded. A command that cannot run on this machine says so in the docs
(``# docs-test: skip: REASON``); at most :data:`MAX_SKIPPED` may. The slow test prints one
row per command with its result and writes them to ``build/doc_commands.txt``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from lab.netlab.netem.check import check as netem_check
from tests.support.doc_commands import (
    Command,
    Recipe,
    count_skipped,
    extract,
    flags,
    read_pages,
    split_jobs,
    strip_comment,
)
from tests.support.doc_runner import ALL_KINDS, Outcome, Plan, Smoke, plan_for, run_all

ROOT = Path(__file__).resolve().parents[2]
VENV_BIN = Path(os.environ.get("VIRTUAL_ENV", ROOT / ".venv")) / "bin"
SMOKE_S = 8  # flight length of a smoke run, s: take-off and the first metres of the square
# a flight whose summary feeds a figure: its counted window (from the take-off's end) must
# hold the figure's window, also on a starved machine (this test runs at idle priority;
# CI once counted nothing in 8 s, and the figure had no samples)
SMOKE_PLOTTED_S = 16
# at idle priority beside make test's flights a spawned slave can take longer than the
# master's 20 s (CI: a fleet of three Zenoh slaves had sent no state after 20 s, and the
# master, starved too, had sent 225 references where ~2,400 are due)
SPAWN_STARTUP_S = 90
MAX_SKIPPED = 4
NO_NETEM = not netem_check().available


def _master(text: str) -> Plan:
    short = re.sub(r"\s--duration\s+\S+", "", text)
    if "--headless" not in short:
        short += " --headless"
    reason = f"headless, {SMOKE_S} s instead of until stopped or its --duration"
    if "betaflight-sitl" in text:
        return _betaflight_flight(text)
    if "--spawn-slave" in text:
        short += f" --set master.slave_startup_timeout_s={SPAWN_STARTUP_S}"
        reason += f"; its slaves given {SPAWN_STARTUP_S} s to start"
    if "--summary" in text:
        return Plan(f"{short} --duration {SMOKE_PLOTTED_S}",
                    f"headless, {SMOKE_PLOTTED_S} s: its summary feeds a figure whose window "
                    "counts from the take-off's end")
    return Plan(f"{short} --duration {SMOKE_S}", reason)


def _betaflight_flight(text: str) -> Plan:
    """A flight on Betaflight's firmware: the firmware built, and the program's --help.
    The SITL's start-up is timing-sensitive (its PID loop may not start on a starved
    CPU), so it does not fly in this idle-priority test; tests/system/test_betaflight.py
    flies the same backend in the flights lane, with its checks."""
    prog = re.match(r"^(\S+ -m \w+)", text)
    assert prog is not None, text
    return Plan(f"make betaflight-sitl && {prog.group(1)} --help",
                "the firmware built and the program's --help: the SITL's start-up is "
                "timing-sensitive, and tests/system/test_betaflight.py flies this backend")


def _window(text: str) -> Plan:
    return Plan(re.sub(r"--window\s+\S+\s+\S+", f"--window 1 {SMOKE_S - 1}", text),
                "the window moved inside the smoke flight that wrote the summary")


def _target(name: str, plan: str, reason: str, expect_rc: int = 0,
            expect_output: str = "") -> Smoke:
    """``make NAME`` wherever the docs show it (a block or a mention) runs as ``plan``."""
    return Smoke(re.compile(rf"^make {re.escape(name)}$"),
                 lambda t: Plan(plan, reason, expect_rc, expect_output), ALL_KINDS)


def _netem_run(text: str) -> Plan:
    flown = text.replace('--pilot square"', f'--pilot square --duration {SMOKE_S}"')
    if NO_NETEM:
        return Plan(flown, "no sch_netem on this kernel: it must say so and exit 2", 2,
                    "has no sch_netem")
    return Plan(flown, f"the master flies {SMOKE_S} s")

# The smoke form of each command, first match wins; anything else runs as the docs write it
# (a mention or a synopsis: as --help, make -n for other targets).
RULES: list[Smoke] = [
    # make test / make test-fast: this test runs inside make test; again would recurse.
    _target("test", "make -n test", "this test runs inside it: only expanded"),
    _target("test-fast", "make -n test-fast", "this test runs inside make test: expanded"),
    # make lint: mypy alone takes about a minute; ruff is the quick half of it.
    _target("lint", "make -n lint && ruff check .", "expanded, and its ruff half run"),
    # the long targets, at the smallest size their programs take (into {work}):
    _target("figures", "make -n figures && python -m lab.experiments --only smith_predictor "
            "--quick --out {work}/figures", "one scenario of chapter 4, --quick"),
    _target("envelope", "make -n envelope && python -m lab.envelope --pilots 2 "
            "--duration-s 5 --settle-s 2 --workers 1 --no-progress --out {work}/env.json "
            "--fig {work}/env.png", "2 pilots for 5 s instead of 1000 for 60 s"),
    _target("compensation", "make -n compensation && python -m lab.delay_margin --help",
            "30 live flights (~13 min; tests/compensation flies its points): expanded, "
            "and its program's --help"),
    _target("playout", "make -n playout && python -m lab.playout --help",
            "30 live flights (~17 min; tests/robustness flies the issue's links): expanded, "
            "and its program's --help"),
    _target("bench", "make -n bench && python -m benchmarks.sim --quick --repeats 1 "
            "--no-rotorpy --no-compile --out {work}/bench.json",
            "--quick, one repeat, no rotorpy install"),
    _target("bench-page", "make -n bench-page && python -m benchmarks.page --seconds 2 "
            "--out {work}/ui.json", "2 s per phase instead of 10"),
    _target("bench-page-real", "make -n bench-page-real && python -m benchmarks.page "
            "--real --help", "real flights under the lock: expanded, and its --help"),
    _target("margins-lmi", "make margins-lmi QUICK=1",
            "its QUICK=1 smoke run (coarse grids, into build/; the full run takes ~3 min)"),
    _target("betaflight-compare", "make -n betaflight-compare && python -m "
            "tests.support.betaflight_compare --help", "12 min of flights under the flight "
            "lock (its table is in docs/betaflight.md): expanded, and its --help"),
    _target("docs", "make -n docs && python -m lab.results --out {work}/results.md",
            "into a scratch file (tests/docs/test_results_doc.py compares the real one)"),
    _target("demo", "make -n demo && python -m examples.page_demo --seconds 3 --port 0",
            "3 s on a free port"),
    _target("chromium", "make chromium", "as it is (the browser tests need it anyway)"),
    _target("clean", "make -n clean", "would delete build/ under this very run: expanded"),
    *([_target("netem-check", "make netem-check", "no sch_netem on this kernel: the check "
               "must say so (it exits 1, make 2)", 2, "has no sch_netem")] if NO_NETEM else
      [_target("netem-check", "make netem-check", "as it is")]),
    # make run / make train: the documented target, headless and short through ARGS.
    Smoke(re.compile(r"^make (run|train)$"),
          lambda t: Plan(f'{t} ARGS="--headless --duration {SMOKE_S}"',
                         f"headless, {SMOKE_S} s (ARGS)")),
    # the robustness flights (~4 min) are part of make test already: collected only, and
    # under a scratch lock (whoever runs this suite may hold the flight lock itself)
    Smoke(re.compile(r"python -m pytest tests/robustness"),
          lambda t: Plan(t.replace("/tmp/quadtele-flight.lock", "{work}/flight.lock")
                         + " --collect-only -q",
                         "its flights run in make test already: collected only, under a "
                         "scratch lock")),
    # kernel netem: where this kernel has no sch_netem, the path must say so and exit 2.
    Smoke(re.compile(r"^python -m lab\.netlab\.netem run"), _netem_run),
    Smoke(re.compile(r"^python -m lab\.plots\.delay .*--window"), _window),
    # the LMI margins: ~3 min in full; --quick (coarse grids, ~12 s)
    Smoke(re.compile(r"^python -m lab\.margins_lmi .*--out build/"),
          lambda t: Plan(f"{t} --quick", "--quick: coarse grids (the full run takes ~3 min)")),
    # the slave on Betaflight's firmware: the SITL built first (the docs build it first)
    Smoke(re.compile(r"^(\.venv/bin/)?python -m slave .*--backend betaflight-sitl"),
          _betaflight_flight),
    # the master (and quadtele run): headless, SMOKE_S seconds.
    Smoke(re.compile(r"^((\.venv/bin/)?python -m master\b|quadtele run\b)"), _master),
]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}",
               SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", PYTHONUNBUFFERED="1")
    env.pop("PYTEST_CURRENT_TEST", None)
    return env


def _report(outcomes: list[Outcome], seconds: float) -> str:
    ran = [o for o in outcomes if o.plan is not None]
    failed = [o for o in ran if not o.ok]
    rows = [o.row() for o in outcomes]
    rows.append(f"{len(outcomes)} commands shown: {len(ran)} run, {len(ran) - len(failed)} "
                f"passed, {len(failed)} failed, {len(outcomes) - len(ran)} marked not "
                f"runnable here; {seconds:.0f} s")
    return "\n".join(rows)


@pytest.mark.slow
@pytest.mark.untimed  # exit codes only: make test runs it at idle priority
@pytest.mark.timeout(600)
def test_every_command_the_docs_show_runs(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Real processes (flights, namespaces); ~2 min."""
    recipes = extract(read_pages(ROOT))
    t0 = time.monotonic()
    # docs/betaflight.md's recipes run in namespaces without a route to the package
    # registry: the firmware is built here first, as the backend's tests build it
    subprocess.run(["make", "betaflight-sitl"], cwd=ROOT, env=_env(), check=False,
                   timeout=900)
    # two at a time, not four: make test runs this in its idle lane beside the timed
    # flights, which it was seen to disturb (fuzz flights failing 5 of 7 beside it, 1 of 6
    # without it); the idle lane has the time (its whole was ~11.5 min of the flights' 16)
    outcomes = run_all(recipes, RULES, ROOT, tmp_path, _env(), workers=2)
    report = _report(outcomes, time.monotonic() - t0)
    (ROOT / "build").mkdir(exist_ok=True)
    (ROOT / "build" / "doc_commands.txt").write_text(report + "\n")
    with capsys.disabled():
        print("\n" + report)
    failed = [o.row() for o in outcomes if o.plan is not None and not o.ok]
    assert not failed, "commands in the docs that do not run:\n" + "\n".join(failed)
    assert len(outcomes) >= 40, f"only {len(outcomes)} commands found in the docs"


def test_the_docs_mark_only_a_handful_of_commands_as_not_runnable_here() -> None:
    recipes = extract(read_pages(ROOT))
    marked = [c for r in recipes for c in r.commands if c.skip]
    assert count_skipped(recipes) <= MAX_SKIPPED, (
        f"{len(marked)} commands marked not runnable (at most {MAX_SKIPPED}): "
        + "; ".join(f"{c.where} {c.text}" for c in marked))
    assert all(len(c.skip or "") >= 10 for c in marked), "every marker gives its reason"


def _broken_copy(tmp_path: Path, addition: str) -> dict[str, str]:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    return {"README.md": readme + addition}


@pytest.mark.slow
@pytest.mark.untimed
def test_a_made_up_command_added_to_a_copy_of_the_readme_fails(tmp_path: Path) -> None:
    """Real processes: the made-up command runs (and fails) in a shell of the runner."""
    pages = _broken_copy(tmp_path, "\n```sh\npython -m master --no-such-flag\n```\n\n"
                                   "Or `python -m slave --frobnicate 3`.\n")
    recipes = [r for r in extract(pages)
               if any(f in r.commands[0].text for f in ("--no-such-flag", "--frobnicate"))]
    assert len(recipes) == 2
    shutil.rmtree(tmp_path / "w", ignore_errors=True)
    outcomes = run_all(recipes, RULES, ROOT, tmp_path / "w", _env())
    assert [o.ok for o in outcomes] == [False, False], _report(outcomes, 0)
    assert "exit 2" in outcomes[0].detail
    assert "--frobnicate" in outcomes[1].detail


def test_the_smoke_form_of_a_master_is_headless_and_short() -> None:
    p = plan_for(_command("python -m master --spawn-slave --duration 40 --pilot square"),
                 "shell", RULES)
    assert p is not None
    assert p.text == ("python -m master --spawn-slave --pilot square --headless "
                      f"--set master.slave_startup_timeout_s={SPAWN_STARTUP_S} "
                      f"--duration {SMOKE_S}")
    assert "headless" in p.reason and f"{SPAWN_STARTUP_S} s to start" in p.reason
    p = plan_for(_command("python -m master --pilot square"), "shell", RULES)
    assert p is not None and "slave_startup" not in p.text  # nothing spawned


def _command(text: str) -> Command:
    return Command("README.md", 1, text)


def test_shell_blocks_become_recipes_with_hosts_jobs_and_continuations() -> None:
    page = ("x\n```sh\n# a comment\nexport K=1\npython -m slave & python client.py\n\n"
            "drone$   python -m slave --slave-host 10.1.2.3 \\\n    --key-file k\n"
            "laptop$  python -m master --master-host 10.1.2.4  # the laptop\n"
            "scp a b:c   # docs-test: skip: needs a second machine\n```\n")
    recipes = extract({"p.md": page})
    assert [r.kind for r in recipes] == ["shell", "shell"]
    first, second = recipes
    assert [(c.text, c.background) for c in first.commands] == [
        ("export K=1", False), ("python -m slave", True), ("python client.py", False)]
    assert second.hosts == ("drone", "laptop")
    assert second.commands[0].text == "python -m slave --slave-host 10.1.2.3 --key-file k"
    assert second.commands[1].text == "python -m master --master-host 10.1.2.4"
    assert second.commands[2].skip == "needs a second machine"
    assert first.block == second.block


def test_synopses_and_mentions_are_checked_against_their_help() -> None:
    page = ("Run `make run` or `python -m lab.envelope --pilots 3`.\n\n```\n"
            "python -m master [--headless]\n    [--duration S]\nnot a command\n```\n")
    recipes = extract({"p.md": page})
    assert [(r.kind, r.commands[0].text) for r in recipes] == [
        ("mention", "make run"), ("mention", "python -m lab.envelope --pilots 3"),
        ("synopsis", "python -m master [--headless] [--duration S]")]
    plans = [plan_for(r.commands[0], r.kind, RULES) for r in recipes]
    assert [p.text for p in plans if p] == [
        "make -n run", "python -m lab.envelope --help", "python -m master --help"]
    assert plans[2] is not None and plans[2].help_flags == ("--duration", "--headless")


def test_comments_and_jobs_respect_quotes() -> None:
    assert strip_comment("a '# not' b  # yes") == "a '# not' b"
    assert split_jobs("a && b & c 2>&1") == ["a && b", "c 2>&1"]
    assert split_jobs("x '&' y") == ["x '&' y"]
    assert flags("m [--a] --b-c=1 x--y") == ["--a", "--b-c"]


def _kinds(recipes: list[Recipe]) -> set[str]:
    return {r.kind for r in recipes}


def test_the_real_docs_have_every_kind_of_command() -> None:
    recipes = extract(read_pages(ROOT))
    assert _kinds(recipes) == {"shell", "synopsis", "mention"}
    assert any(r.hosts for r in recipes), "the two-host recipes are found"
