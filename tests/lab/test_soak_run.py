"""A short real soak (``python -m lab.soak``, 1.5 min): the real master, its page open in
headless Chromium, its slave, the relay and the recorder, sampled every 10 s. Its checks
do not depend on timing (it runs in the ``untimed`` lane, at idle priority, where the
loops' timing verdicts mean nothing): every process is sampled alive at every sample, the
page answers, the flight log grows, no file descriptor leaks, the verdicts and the figure
are written, and nothing the soak started is left running. At normal priority (run
alone) its flight also has no failsafe."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from common.link import Mode
from tests.support.browser import alive, ensure_chromium

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.untimed  # processes alive, files, exit codes; no timing is judged
@pytest.mark.timeout(420)
def test_a_short_soak_samples_every_process_and_cleans_up(tmp_path: Path) -> None:
    ensure_chromium()
    out, fig = tmp_path / "soak.json", tmp_path / "soak.png"
    proc = subprocess.run(
        [sys.executable, "-m", "lab.soak", "--minutes", "1.5", "--sample-s", "10",
         "--warmup-min", "0.25", "--dir", str(tmp_path / "run"), "--out", str(out),
         "--figure", str(fig)], cwd=ROOT, capture_output=True, text=True, timeout=400,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"})
    text = proc.stdout + proc.stderr
    assert proc.returncode in (0, 1), text  # 1: a criterion failed (timing, at idle)
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert len(rows) == 9, text
    assert text.count("soak ") >= len(rows)  # a progress line per sample
    for r in rows:
        for p in ("master", "page", "slave"):
            assert r[p] is not None and r[p]["rss_mb"] > 10, (p, r)
        assert r["page_fields"], r  # the page in Chromium answered
        assert r["status_t_s"] is not None, r  # the master's --status lines come
    mcap = [r["files"]["mcap"] for r in rows]
    assert all(b >= a for a, b in itertools.pairwise(mcap)) and mcap[-1] > mcap[0], mcap
    for p in ("master", "slave"):
        fds = [r[p]["fds"] for r in rows]
        assert max(fds) - min(fds) <= 2, (p, fds)
    v = doc["verdicts"]
    assert {p: v["rss"][p]["samples"] for p in ("master", "page", "slave")} == \
        {"master": 8, "page": 8, "slave": 8}, v["rss"]
    assert v["mcap"]["rate_bytes_per_min"], v["mcap"]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a link-loss failsafe is a timing verdict: at idle priority (make test's untimed
    # lane) the flights beside it starve the soak's slave and its master for longer than
    # the 0.5 s hold (5 failsafes were seen there); at normal priority there must be none.
    # After one, the slave's mode is where the failsafe chain left it at the last sample:
    # the hold latches until the pilot acts (CI saw "hold" at load 6.6), a longer loss
    # lands it, and the hover pilot re-arms after a landing (CI saw "armed" after 6
    # failsafes at load 9.0): any mode of the slave's then, but a mode it reported
    failsafes = doc["summary"]["failsafe_events"]
    if os.sched_getscheduler(0) != os.SCHED_IDLE:
        assert failsafes == 0, doc["summary"]
        assert rows[-1]["slave_mode"] == "flying", rows[-1]
    else:
        print(f"\nat idle priority: {failsafes} link-loss failsafes, slave "
              f"{rows[-1]['slave_mode']} at the last sample")
        # (a failsafe after the last sample leaves it "flying" there)
        allowed = {m.value for m in Mode} if failsafes else {"flying"}
        assert rows[-1]["slave_mode"] in allowed, (failsafes, rows[-1])
    assert doc["master_exit"] == 0, text
    assert not [p for p in doc["pids"].values() if alive(p)], doc["pids"]
