"""``--status FILE`` (master/status.py): one whole JSON line per interval, with what
happened in that interval only."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from master.status import StatusLog, interval_error


def test_interval_error_is_the_rms_of_the_new_samples_only() -> None:
    # 100 samples of 1 m, then 100 of 3 m: the second interval's RMS is 3 m
    assert interval_error(100, 100.0, 200, 100.0 + 900.0) == pytest.approx(3.0)
    assert interval_error(5, 2.0, 5, 2.0) is None


def test_status_lines_cover_their_interval(tmp_path: Path) -> None:
    p = tmp_path / "status.jsonl"
    s = StatusLog(p, every_s=1.0)
    assert not s.due(10.0)  # starts the clock
    assert not s.due(10.5) and s.due(11.0)
    periods = [0.01] * 100
    s.write(11.0, ticks=100, overruns=1, recent_periods_s=periods, err_n=100,
            err_sum_sq=100.0, err_max=1.2, slave={"overruns": 0}, link=None)
    assert not s.due(11.5) and s.due(12.0)
    s.write(12.0, ticks=150, overruns=1, recent_periods_s=periods[:50] + [0.05] * 50,
            err_n=200, err_sum_sq=1000.0, err_max=3.0, slave=None, link=None)
    s.close()
    a, b = (json.loads(x) for x in p.read_text().splitlines())
    assert a["master_loop"]["ticks"] == 100 and a["master_loop"]["overruns"] == 1
    assert a["error"]["rms_m"] == 1.0 and a["t_s"] == 1.0
    # the second line: 50 ticks, all of them the newest (50 ms) periods, no new overrun
    assert b["master_loop"] == {"ticks": 50, "overruns": 0, "period_ms_p50": 50.0,
                                "period_ms_p99": 50.0, "period_ms_max": 50.0}
    assert math.isclose(b["error"]["rms_m"], 3.0) and b["error"]["samples"] == 100


def test_status_interval_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--status-every must be > 0"):
        StatusLog(tmp_path / "s.jsonl", 0.0)
