"""The fixed-rate absolute-deadline loop (common/timing.py, of the slave and the master):
logic with a fake clock, then the achieved rate of the real loop (in-process and as
``python -m slave``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.realtime import request_realtime
from common.timing import FixedRateLoop, PeriodStats
from tests.support.slave_process import ROOT, free_port


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        self.t += 1e-6  # every read costs a microsecond (ends the spin)
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_deadlines_are_absolute() -> None:
    c = FakeClock()
    loop = FixedRateLoop(500, spin_s=2e-4, clock=c, sleep=c.sleep)
    t0 = loop.wait()
    ticks = []
    for k in range(1, 101):
        c.t += 0.0007 if k % 2 else 0.0013  # uneven work: errors must not accumulate
        ticks.append(loop.wait())
    assert ticks[-1] - t0 == pytest.approx(100 * 0.002, abs=1e-5)
    assert loop.stats.overruns == 0
    assert all(s == pytest.approx(0.002 - w - 2e-4, abs=1e-5)
               for s, w in zip(c.slept[:2], (0.0007, 0.0013), strict=True))


def test_overrun_catches_up_and_resync() -> None:
    c = FakeClock()
    loop = FixedRateLoop(500, spin_s=0.0, resync_after_periods=10, clock=c, sleep=c.sleep)
    loop.wait()
    c.t += 0.005  # work took 2.5 periods: two late ticks, run back to back
    loop.wait()
    loop.wait()
    assert loop.stats.overruns == 2
    loop.wait()
    assert loop.stats.overruns == 2  # back on schedule
    c.t += 0.5  # stalled 250 periods: restart the schedule instead of 250 catch-up ticks
    t = loop.wait()
    assert loop.stats.resyncs == 1
    assert loop.wait() == pytest.approx(t + 0.002, abs=1e-5)


def test_stats_snapshot_and_errors() -> None:
    c = FakeClock()
    loop = FixedRateLoop(250, clock=c, sleep=c.sleep)
    for _ in range(50):
        loop.wait()
    s = loop.stats.snapshot()
    assert s.ticks == 50 and s.loop_hz == pytest.approx(250, rel=1e-3)
    assert s.period_error_p99_ms < 0.01
    assert set(s.as_dict()) >= {"loop_hz", "period_error_p50_ms", "period_error_p99_ms",
                                "overruns"}
    with pytest.raises(ValueError, match="rate"):
        FixedRateLoop(0)


@pytest.mark.realtime  # a wall-clock bound: not in make test's idle lane
def test_real_loop_rate_in_process() -> None:
    """2 s at 500 Hz with normal priority, no work: measurement printed, mean rate bounded."""
    loop = FixedRateLoop(500)
    c0, t0 = time.process_time(), time.perf_counter()
    end = t0 + 2.0
    while loop.wait() < end:
        pass
    s = loop.stats.snapshot()
    cpu = 100 * (time.process_time() - c0) / (time.perf_counter() - t0)
    print(f"\nin-process loop: {s.loop_hz:.1f} Hz, period error p50 {s.period_error_p50_ms:.3f} "
          f"ms p99 {s.period_error_p99_ms:.3f} ms max {s.period_error_max_ms:.2f} ms, "
          f"overruns {s.overruns}, resyncs {s.resyncs}, CPU {cpu:.0f} %")
    # Generous: the shared development machine is often loaded (resyncs drop ticks).
    assert s.loop_hz == pytest.approx(500, rel=0.10)


@pytest.mark.slow
@pytest.mark.timeout(60)
@pytest.mark.parametrize("realtime", [False, True])
def test_slave_process_rate_and_clean_stop(tmp_path: Path, realtime: bool) -> None:
    """``python -m slave`` idle for ~3 s, stopped by SIGINT, summary to --summary FILE."""
    out = tmp_path / "summary.json"
    args = [sys.executable, "-m", "slave", "--summary", str(out),
            "--set", f"link.master_port={free_port()}", "--set", f"link.slave_port={free_port()}"]
    if realtime:
        args.append("--realtime")
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=os.environ.copy())
    try:
        deadline = time.monotonic() + 40
        lines: list[str] = []
        assert proc.stderr is not None
        while time.monotonic() < deadline:  # wait for "slave ready" on stderr
            line = proc.stderr.readline()
            lines.append(line)
            if "slave ready" in line or not line:
                break
        assert any("slave ready" in ln for ln in lines), "".join(lines)
        time.sleep(3.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert stdout.strip() == ""  # the summary went to the file
    s = json.loads(out.read_text())
    rt = s["realtime"]
    print(f"\npython -m slave{' --realtime' if realtime else ''} ({rt.get('message', '-')}): "
          f"{s['loop_hz']} Hz, period error p50 {s['period_error_p50_ms']} ms p99 "
          f"{s['period_error_p99_ms']} ms, overruns {s['overruns']}, resyncs "
          f"{s['loop']['resyncs']}, CPU {s['cpu_percent']} %")
    assert s["stopped_by"] == "SIGINT" and s["final_mode"] == "idle"
    assert rt["requested"] is realtime
    if realtime and rt["granted"]:
        assert s["loop_hz"] == pytest.approx(500, rel=0.02)
    else:
        assert s["loop_hz"] == pytest.approx(500, rel=0.10)


@pytest.mark.slow
def test_request_realtime_reports() -> None:
    """Ask for SCHED_FIFO in a child (never in the test process) and get a sentence."""
    code = ("from common.realtime import request_realtime; ok, msg = request_realtime(5); "
            "print(ok, msg)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 0, r.stderr
    assert "SCHED_FIFO" in r.stdout
    assert callable(request_realtime)


def test_whole_run_percentiles_from_histogram() -> None:
    st = PeriodStats(0.002, window=10)
    t = 0.0
    st.on_tick(t)
    errors_us = [10] * 97 + [300, 1000, 5000]  # 100 intervals
    for e in errors_us:
        t += 0.002 + e * 1e-6
        st.on_tick(t)
    s = st.snapshot()
    assert s.period_error_p50_ms == pytest.approx(0.0105, abs=0.0011)
    assert s.period_error_p99_ms == pytest.approx(1.0005, abs=0.0011)
    assert s.period_error_max_ms == pytest.approx(5.0, abs=1e-6)
    # the window (last 10 intervals) sees the tail only
    assert st.recent().period_error_p99_ms > 3.0
