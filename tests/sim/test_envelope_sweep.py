"""The offline envelope sweep (lab/envelope.py), small: 8 beginners × 10 s, both
delays, through the command line. The file has the documented schema and every flight
stays inside the bounds (design §8: the full run is 1000 pilots, ``make envelope``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common.sim import kernels as kern

pytestmark = pytest.mark.skipif(not kern.HAVE_NUMBA, reason="the sweep needs numba")

ROW_KEYS = {"seed", "delay_s", "max_outside_box_m", "max_tilt_deg", "min_flying_altitude_m",
            "rms_error_m", "max_error_m", "time_at_limits_s", "violations", "inside"}
PILOTS, DURATION_S = 8, 10.0


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    from lab.envelope import main

    d = tmp_path_factory.mktemp("envelope")
    out, fig = d / "envelope.json", d / "envelope.png"
    rc = main(["--pilots", str(PILOTS), "--duration-s", str(DURATION_S), "--settle-s", "2",
               "--seed", "100", "--batch", "4", "--out", str(out), "--fig", str(fig),
               "--no-progress"])
    assert rc == 0
    return json.loads(out.read_text()), fig


def test_the_file_has_one_row_per_pilot_and_delay_with_every_metric(sweep: tuple) -> None:
    data, fig = sweep
    rows = data["flights"]
    assert len(rows) == PILOTS * 2
    assert {(r["seed"], r["delay_s"]) for r in rows} == \
        {(s, d) for s in range(100, 100 + PILOTS) for d in (0.0, 0.25)}
    for r in rows:
        assert set(r) == ROW_KEYS, set(r) ^ ROW_KEYS
        for k in ("max_outside_box_m", "max_tilt_deg", "min_flying_altitude_m",
                  "rms_error_m", "max_error_m"):
            assert isinstance(r[k], float) and math.isfinite(r[k]), (k, r)
        assert set(r["time_at_limits_s"]) == {"virtual", "slave"}
        assert {"tilt", "thrust", "rate", "speed", "box", "ref_speed"} <= \
            set(r["time_at_limits_s"]["slave"])
        assert r["time_at_limits_s"]["virtual"], "the virtual drone's limits are reported"
        for side in ("virtual", "slave"):
            for v in r["time_at_limits_s"][side].values():
                assert 0.0 <= v <= DURATION_S + 2.0 + 1e-9
    assert fig.stat().st_size > 20_000


def test_the_summary_counts_the_flights_and_gives_percentiles(sweep: tuple) -> None:
    data, _ = sweep
    s = data["summary"]
    assert s["pilots"] == PILOTS and s["delays_s"] == [0.0, 0.25]
    assert s["all"]["flights"] == 2 * PILOTS
    assert set(s["by_delay"]) == {"0", "0.25"}
    rows = data["flights"]
    assert s["all"]["inside"] == sum(r["inside"] for r in rows)
    for d, st in s["by_delay"].items():
        assert st["flights"] == PILOTS
        assert st["inside"] == sum(r["inside"] for r in rows if f"{r['delay_s']:g}" == d)
    for st in (s["all"], *s["by_delay"].values()):
        assert {"p50", "p90", "p99", "max"} <= set(st["max_tilt_deg"])
        assert {"min", "p1", "p50"} <= set(st["min_flying_altitude_m"])
    assert s["wall_time_s"] > 0
    assert s["bounds"]["max_outside_box_m"] == 0.1


def test_every_flight_stays_inside_the_bounds(sweep: tuple) -> None:
    data, _ = sweep
    s = data["summary"]
    bad = [(r["seed"], r["delay_s"], r["violations"]) for r in data["flights"]
           if not r["inside"]]
    assert not bad, bad
    assert s["all"]["fraction_inside"] == 1.0
    rows = data["flights"]
    assert max(r["max_outside_box_m"] for r in rows) <= 0.1
    assert max(r["max_tilt_deg"] for r in rows) <= s["bounds"]["max_tilt_deg"]
    assert min(r["min_flying_altitude_m"] for r in rows) > 0.0


def test_the_pilots_were_aggressive_and_the_delay_costs_tracking(sweep: tuple) -> None:
    """The flights are not trivially inside: the limits were met, and the 250 ms delay
    makes the real drone trail the virtual one further."""
    data, _ = sweep
    rows = data["flights"]
    assert np.mean([sum(r["time_at_limits_s"]["slave"].values()) for r in rows]) > 0.5
    assert np.mean([sum(r["time_at_limits_s"]["virtual"].values()) for r in rows]) > 0.5
    by = {(r["seed"], r["delay_s"]): r for r in rows}
    worse = [by[(s, 0.25)]["rms_error_m"] > by[(s, 0.0)]["rms_error_m"]
             for s in range(100, 100 + PILOTS)]
    assert all(worse), worse


def test_bounds_name_the_limit_a_flight_breaks() -> None:
    from common.control.envelope import Envelope
    from lab.envelope import Bounds

    env = Envelope(0.42, 9.81, 8.24)   # tilt limit 35°: bound 45°
    ok = {"max_outside_box_m": 0.1, "max_tilt_deg": 45.0, "min_flying_altitude_m": 0.01}
    b = Bounds()
    assert b.violations(ok, env) == []
    assert b.violations({**ok, "max_outside_box_m": 0.11}, env) == ["outside_box"]
    assert b.violations({**ok, "max_tilt_deg": 45.1}, env) == ["tilt"]
    assert b.violations({**ok, "min_flying_altitude_m": 0.0}, env) == ["floor"]
    nan = dict.fromkeys(ok)   # a diverged flight: every metric None
    assert b.violations(nan, env) == ["outside_box", "tilt", "floor"]


def test_tilt_is_the_angle_of_the_body_up_axis_from_z_r() -> None:
    from lab.envelope import tilt_deg

    def about(axis: list[float], deg: float) -> list[float]:
        h = math.radians(deg) / 2
        return [math.cos(h), *(math.sin(h) * np.array(axis))]

    q = np.array([about([1, 0, 0], 0), about([1, 0, 0], 30), about([0, 1, 0], 90),
                  about([0, 0, 1], 170), about([1, 1, 0] / np.sqrt(2), 179)])
    assert tilt_deg(q) == pytest.approx([0, 30, 90, 0, 179], abs=1e-6)


@pytest.mark.parametrize(("args", "message"), [
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--delays", "0,0"], "--delays must not repeat"),
    (["--duration-s", "inf"], "--duration-s must be > 0"),
])
def test_a_sweep_that_cannot_be_flown_is_refused_in_one_line(
        args: list[str], message: str, capsys: pytest.CaptureFixture) -> None:
    """The checks the avoidance sweep shares (lab.envelope.SweepConfig)."""
    from lab.envelope import main

    assert main([*args, "--pilots", "1", "--no-progress", "--out", "/nonexistent/x.json"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
