"""Link robustness (design §6), cases (c), (d): link outages mid-flight, with the relay's
``outage AT DURATION``.

Our own chain (:func:`fly_chain`): the relay CLI is started once master and slave run,
so relay time 0 is ~0.3 s before the link comes up and ``outage 5s …`` falls in the
square (the slave flies from ~2.5 s) however long the two ends took to start.

What is measured, precisely:

* hold latency — the slave's own *reference age* (now − send stamp of the newest
  reference it accepted, both CLOCK_MONOTONIC on this host) in the first StateReport
  that says ``hold``. The relay drops everything sent from the outage start, and the
  master sends every 10 ms, so this age is the time from the outage start to the hold
  (to within 10 ms + the one-way delay, ~0.1 ms). It must be ≥ the 0.5 s silence
  threshold and ≤ threshold + 0.5 s.
* positions — every StateReport the master recorded (100 Hz), in V, against the box.

The two flights are independent and fly at the same time (:mod:`tests.support.pairs`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.support.pairs import fly_two_at_a_time
from tests.support.robustness import (
    BOX_HI,
    BOX_LO,
    flight_row,
    fly_chain,
    in_box,
    record_row,
    with_own_procs,
)

pytestmark = pytest.mark.slow

HOLD_AFTER_S = 0.5  # configs/default.toml [slave] hold_after_s
LAND_AFTER_S = 5.0  # [slave] land_after_s
OUTAGE_2S = "outage 5s 2s"  # up only
OUTAGE_10S = "outage 5s 10s"  # both ways


def _transition(sl: dict, cause: str) -> dict:
    hits = [t for t in sl["transitions"] if t["cause"] == cause]
    assert hits, f"no {cause} transition: {sl['transitions']}"
    return hits[0]


def test_two_second_outage_slave_holds_then_follows_again(flights, request):
    impair_up, out_s = OUTAGE_2S, 2.0
    f = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    real = f.record["/real/state"]
    t = np.array([m["t_s"] for m in real])
    modes = [m["mode"] for m in real]
    pos = np.array([m["position_v"] for m in real])
    i_hold = modes.index("hold")
    assert "flying" in modes[:i_hold], "the outage did not start in flight"
    age_at_hold_s = real[i_hold]["ref_age_ms"] / 1e3
    t_out = t[i_hold] - age_at_hold_s  # outage start on the master's time axis (±10 ms)
    held = [i for i, m in enumerate(modes) if m == "hold"]
    anchor = pos[held[0]]
    drift = float(np.max(np.linalg.norm(pos[held] - anchor, axis=1)))
    after = [i for i in range(held[-1] + 1, len(real)) if modes[i] == "flying"]
    assert after, f"the slave never flew again after the hold: {sl['transitions']}"
    t_fly_again = t[after[0]] - (t_out + out_s)
    # follows again: tracking error from 1 s after it is back in flying until landing
    err = f.record["/error/position"]
    t_land = min((m["t_s"] for m in real if m["mode"] == "landing" and m["t_s"] > t[after[0]]),
                 default=t[-1])
    tail = [m["norm"] for m in err if t[after[0]] + 1.0 <= m["t_s"] <= t_land]
    tail_rms = math.sqrt(float(np.mean(np.square(tail)))) if tail else math.nan
    tail_max = max(tail) if tail else math.nan
    print(f"\n(c) {impair_up} (master→slave lost {r['up']['outage']} references): hold entered "
          f"{age_at_hold_s * 1e3:.1f} ms after the outage start (threshold "
          f"{HOLD_AFTER_S * 1e3:.0f} ms, +{(age_at_hold_s - HOLD_AFTER_S) * 1e3:.1f} ms); "
          f"hold drift {drift:.3f} m; flying again {t_fly_again:.2f} s after the link "
          f"returned; tracking after that RMS {tail_rms:.3f} m max {tail_max:.3f} m; "
          f"whole flight RMS {s['rms_position_error_m']} m max {s['max_position_error_m']} m; "
          f"slave failsafes {sl['failsafe_events']}; box min {pos.min(0).round(3).tolist()} "
          f"max {pos.max(0).round(3).tolist()}")
    # the relay really cut the link for 2 s (200 references at 100 Hz)
    _cut_for(out_s, r["up"]["outage"], _rate_up_hz(s))
    assert r["down"]["outage"] == 0
    # holds: at the threshold, not before, and within 0.5 s of (outage start + threshold)
    assert HOLD_AFTER_S <= age_at_hold_s <= HOLD_AFTER_S + 0.5, age_at_hold_s
    assert sl["failsafe_events"] == {"link_lost_hold": 1}, sl["failsafe_log"]
    assert drift < 0.5, drift
    # never leaves the workspace box (every 100 Hz report of the flight)
    assert all(in_box(p) for p in pos), (pos.min(0), pos.max(0), BOX_LO, BOX_HI)
    # follows again once the link is back: re-armed, resumed, flying, tracking
    assert s["pilot_rearms"] >= 1, "the scripted pilot never re-armed"
    assert _transition(sl, "resume")["from"] == "hold"
    assert 0 < t_fly_again < 6.0, t_fly_again
    assert tail and tail_rms < 0.3, (tail_rms, tail_max)
    assert s["mission_done"] and sl["final_mode"] in ("idle", "landed") and not sl["armed"]
    assert sl["transitions"][-1]["to"] in ("landed", "idle"), sl["transitions"]
    record_row(flight_row(
        "c_outage_2s", f"up: {impair_up} (relay time)", f,
        hold_after_outage_start_ms=round(age_at_hold_s * 1e3, 1),
        hold_latency_beyond_threshold_ms=round((age_at_hold_s - HOLD_AFTER_S) * 1e3, 1),
        hold_drift_m=round(drift, 3), flying_again_after_link_back_s=round(t_fly_again, 2),
        tracking_after_resume_rms_m=round(tail_rms, 4),
        tracking_after_resume_max_m=round(tail_max, 4),
        left_box=False))


def _rate_up_hz(summary: dict) -> float:
    """The references the master sent per second over its flight."""
    return summary["refs_sent"] / summary["duration_s"]


def _cut_for(out_s: float, dropped: int, rate_hz: float) -> None:
    """The relay dropped what ``out_s`` of the stream holds, within 20 %, at the rate the
    sender kept over its flight (a loaded master keeps less than its 100 Hz: make test
    saw 896 references cut by the 10 s outage and 169 by the 2 s one)."""
    expected = rate_hz * out_s
    print(f'\ncut {dropped} in {out_s} s at {rate_hz:.1f} Hz: {dropped / expected:.3f} of expected')
    assert 0.8 * expected <= dropped <= 1.2 * expected, (dropped, out_s, rate_hz)


def test_ten_second_outage_slave_lands_and_disarms(flights, request):
    impair, out_s = OUTAGE_10S, 10.0
    f = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    hold = _transition(sl, "link_lost_hold")
    land = _transition(sl, "link_lost_land")
    touch = [tr for tr in sl["transitions"] if tr["cause"] == "touchdown"
             and tr["t_s"] >= land["t_s"]]
    assert touch, sl["transitions"]
    # landing began land_after_s after the last reference, i.e. 4.5 s after the hold
    hold_to_land = land["t_s"] - hold["t_s"]
    landed_after_outage_start = touch[0]["t_s"] - hold["t_s"] + HOLD_AFTER_S
    real = f.record["/real/state"]
    t = np.array([m["t_s"] for m in real])
    gap = int(np.argmax(np.diff(t)))
    first_back = real[gap + 1]
    pos = np.array([m["position_v"] for m in real])
    print(f"\n(d) {impair} both ways: hold at the threshold, landing "
          f"{hold_to_land:.3f} s later, touchdown {landed_after_outage_start:.2f} s after "
          f"the outage start (≈ from the last reference), disarmed; first report after the "
          f"link returned ({np.diff(t)[gap]:.2f} s gap): mode {first_back['mode']}, armed "
          f"{first_back['armed']}, failsafe {first_back['failsafe']}; final position "
          f"{sl['final_position_r']}; failsafes {sl['failsafe_events']}")
    assert hold["from"] == "flying", "the outage did not start in flight"
    assert hold["to"] == "hold" and land["from"] == "hold" and land["to"] == "landing"
    assert abs(hold_to_land - (LAND_AFTER_S - HOLD_AFTER_S)) < 0.1, hold_to_land
    assert landed_after_outage_start < out_s, "did not land while the link was down"
    assert sl["failsafe_events"] == {"link_lost_hold": 1, "link_lost_land": 1}, sl["failsafe_log"]
    # disarmed on touchdown: the first report after the outage already says so, and the
    # slave never armed again (the master's late land/disarm commands only end in idle)
    assert np.diff(t)[gap] > out_s - 1.0
    assert first_back["mode"] in ("landed", "idle") and first_back["armed"] is False
    assert first_back["failsafe"] == "link_lost_land"
    after = sl["transitions"][sl["transitions"].index(touch[0]) + 1:]
    assert all(tr["to"] not in ("armed", "takeoff", "flying") for tr in after), after
    assert not sl["armed"] and sl["final_position_r"][2] <= 0.03
    assert all(in_box(p) for p in pos)
    _cut_for(out_s, r["up"]["outage"], _rate_up_hz(s))
    _cut_for(out_s, r["down"]["outage"], sl["link"]["sent"] / sl["wall_s"])
    assert s["failsafe_kinds"].get("link_lost_land") == 1, s["failsafe_kinds"]  # shown
    record_row(flight_row(
        "d_outage_10s", f"both: {impair} (relay time)", f,
        hold_to_landing_s=round(hold_to_land, 3),
        touchdown_after_outage_start_s=round(landed_after_outage_start, 2),
        disarmed_on_touchdown=True, left_box=False))


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    """The two outage flights, at the same time (the 10 s one is the longer: first)."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        "test_ten_second_outage_slave_lands_and_disarms": with_own_procs(
            lambda procs, d: fly_chain(procs, d, impair_up=OUTAGE_10S, impair_down=OUTAGE_10S,
                                       seed=22, min_elapsed_s=5.0 + 10.0 + 1.5)),
        "test_two_second_outage_slave_holds_then_follows_again": with_own_procs(
            lambda procs, d: fly_chain(procs, d, impair_up=OUTAGE_2S, seed=21)),
    })
