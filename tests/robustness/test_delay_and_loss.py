"""Link robustness (design §6), cases (a), (b): the scripted square through the master's
``--impair`` relay.

Real ``python -m master --spawn-slave --impair ...`` processes; the square is shortened
by config (1 m side); each test prints its figures and writes its row of
build/robustness.json. The four flights are independent: one module fixture flies them
two at a time (:mod:`tests.support.pairs`); the last two fly among the pillars of
configs/worlds/pillars.toml (docs/world.md).
"""

from __future__ import annotations

import math

import pytest

from common.world.world import World
from tests.support.map_check import logged_map_precision
from tests.support.pairs import fly_two_at_a_time
from tests.support.robustness import (
    ROOT,
    SHORT_SQUARE,
    Flight,
    flight_row,
    fly_master,
    in_box,
    record_row,
    with_own_procs,
)

pytestmark = pytest.mark.slow


def _assert_completed_without_failsafe(f: Flight) -> None:
    s, sl = f.summary, f.slave
    assert s["mission_done"], "the square was not finished"
    assert s["commands_issued"] == ["arm", "takeoff", "land", "disarm"], s["commands_issued"]
    assert s["commands_refused"] == {} and sl["command_refusals"] == {}, s["command_results"]
    assert s["failsafe_events"] == 0, s["failsafe_kinds"]
    assert sl["failsafe_events"] == {}, sl["failsafe_log"]
    assert sl["final_mode"] in ("idle", "landed") and not sl["armed"], sl["transitions"]
    modes = [t["to"] for t in sl["transitions"]]
    assert modes[:4] == ["armed", "takeoff", "flying", "landing"], sl["transitions"]
    assert "hold" not in modes, sl["transitions"]
    real = f.record.get("/real/state", [])
    assert real and all(in_box(m["position_v"]) for m in real), "slave left the workspace box"


def test_clean_link_baseline_square_flight(flights, request):
    """Not an issue-5 item: the reference row of the table (no relay, no impairment)."""
    f = flights.take(request.node.name)
    s, sl = f.summary, f.slave
    print(f"\n(0) no impairment: RMS {s['rms_position_error_m']} m, max "
          f"{s['max_position_error_m']} m, failsafe events {f.failsafe_events}, RTT p50 "
          f"{s['link_rtt_ms_p50']} ms, slave rejected {sl['rejected_by_reason']}")
    _assert_completed_without_failsafe(f)
    assert sl["refs_rejected"] == 0 and s["datagrams_rejected_master"] == 0
    assert s["rms_position_error_m"] < 0.3
    record_row(flight_row("0_baseline", "none (no relay)", f))


DELAY_REORDER = "delay 100ms 20ms reorder 10%"
LOSS = "loss 20%"
PILLARS_AND_SCANNER = ('world.file="worlds/pillars.toml"', 'sensor.preset="scan2d"')
"""The loss flight flies among the pillars with a scanner (docs/world.md): no new flight."""
NO_SLAVE_AVOIDANCE = 'avoidance.enabled="off"'
"""The loss flight's slave avoidance (on by default with a world file) stays off, as it
has always flown: the avoidance square below is the flight that turns it on."""


def test_delay_100ms_jitter_20ms_reorder_10pct_flight_completes_without_failsafe(flights,
                                                                                request):
    impair = DELAY_REORDER
    f = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    print(f"\n(a) {impair} both ways: RMS {s['rms_position_error_m']} m, max "
          f"{s['max_position_error_m']} m, failsafe events {f.failsafe_events}, RTT p50 "
          f"{s['link_rtt_ms_p50']} ms; slave accepted {sl['refs_accepted']} rejected "
          f"{sl['rejected_by_reason']} of {s['refs_sent']} sent; relay up "
          f"{r['up']['received']} in / {r['up']['sent']} out, reordered {r['up']['reordered']}, "
          f"delay mean {r['up']['delay_mean_ms']:.1f} ms p99 {r['up']['delay_p99_ms']:.1f} ms; "
          f"one-way delay of the accepted states p50 {s['link_one_way_ms_p50']} ms")
    _assert_completed_without_failsafe(f)
    assert r["up"]["reordered"] > 0 and r["down"]["reordered"] > 0
    # 10 % of the packets overtake the queue: what arrives after them is older, rejected
    assert set(sl["rejected_by_reason"]) <= {"stale", "duplicate"}, sl["rejected_by_reason"]
    # the accepted references are biased towards the early (reordered, undelayed) ones, so
    # the RTT of what is used lies between one and two delays
    assert 40 <= s["link_rtt_ms_p50"] <= 260, s["link_rtt_ms_p50"]
    rms = s["rms_position_error_m"]
    assert rms is not None and math.isfinite(rms) and rms < 0.5, rms
    record_row(flight_row("a_delay_jitter_reorder", impair, f))


def test_twenty_percent_random_loss_flight_completes_without_failsafe(flights, request):
    impair = LOSS
    f = flights.take(request.node.name)
    s, sl, r = f.summary, f.slave, f.relay
    print(f"\n(b) {impair} both ways: RMS {s['rms_position_error_m']} m, max "
          f"{s['max_position_error_m']} m, failsafe events {f.failsafe_events}; relay up "
          f"lost {r['up']['lost']} of {r['up']['received']}, down lost {r['down']['lost']} of "
          f"{r['down']['received']}; slave accepted {sl['refs_accepted']} of "
          f"{s['refs_sent']} sent")
    _assert_completed_without_failsafe(f)
    for d in (r["up"], r["down"]):
        assert 0.15 <= d["lost"] / d["received"] <= 0.25, d
    # every reference that survived the relay was accepted (loss leaves only gaps)
    assert sl["refs_rejected"] == 0, sl["rejected_by_reason"]
    assert sl["refs_accepted"] > 0.6 * (s["duration_s"] - 2.0) * 100, sl["refs_accepted"]
    rms = s["rms_position_error_m"]
    assert rms is not None and math.isfinite(rms) and rms < 0.3, rms
    # flown in the pillars world with the 2D scanner on: the master passed world.file and
    # sensor.preset on to the slave it spawned (it never reads the world itself), and its
    # summary carries the slave's world figures: its closest approach is the one of the
    # drone's recorded positions (100 Hz of the slave's 500) to the pillars.
    print(f"    pillars world: collisions {sl['collisions']}, min obstacle distance "
          f"{sl['min_obstacle_distance_m']} m, within the safety distance "
          f"{sl['time_within_safety_s']} s; sensor {sl['sensor']}; loop p99 "
          f"{sl['period_error_p99_ms']} ms")
    assert sl["world"]["name"] == "pillars" and sl["world"]["obstacles"] == 8, sl["world"]
    pillars = World.load(ROOT / "configs" / "worlds" / "pillars.toml", [-4, -4, 0], [4, 4, 3])
    rec_min = min(pillars.distances(m["position_r"])[0] for m in f.record["/real/state"]
                  if m["mode"] in ("takeoff", "flying", "hold", "landing")) - 0.26
    assert sl["collisions"] == 0 and 0.2 < sl["min_obstacle_distance_m"] < 1.0, sl
    assert rec_min - 0.05 <= sl["min_obstacle_distance_m"] <= rec_min + 1e-3, (rec_min, sl)
    sensor = sl["sensor"]
    # 360 in the plane + 26 rangers (up, down, the down cone)
    assert sensor["preset"] == "scan2d" and sensor["rays_per_scan"] == 386, sensor
    assert sensor["scans"] >= 0.9 * 10 * (s["duration_s"] - 2.0), sensor
    assert sensor["returns"] > 0.95 * sensor["rays"], sensor  # a closed room: every beam ends
    record_row(flight_row("b_random_loss", impair, f))


AVOIDING = (*SHORT_SQUARE, "pilot.square_side_m=2.0", *PILLARS_AND_SCANNER,
            'avoidance.enabled="on"')
"""A 2 m square whose three far corners are pillars of the pillars world: the slave's
own avoidance must hold the real drone off them (docs/world.md)."""


def test_the_slave_avoids_the_pillars_the_square_flies_through(flights, request):
    """The scripted square through three pillars, the slave's avoidance on: no collision
    (the harness fails a flight that collided), the drone kept beyond half the safety
    distance, and the avoidance acting. Without it the same reference collides
    (tests/slave/test_avoidance.py, in-process)."""
    f = flights.take(request.node.name)
    s, sl = f.summary, f.slave
    av = sl["avoidance"]
    print(f"\n(avoidance) 2 m square through the pillars: collisions {sl['collisions']}, min "
          f"obstacle distance {sl['min_obstacle_distance_m']} m, at the limit "
          f"{av['time_at_limit_s']} s, RMS {s['rms_position_error_m']} m, max "
          f"{s['max_position_error_m']} m; loop p99 {sl['period_error_p99_ms']} ms")
    assert s["mission_done"] and s["failsafe_events"] == 0 and sl["failsafe_events"] == {}
    assert sl["collisions"] == 0 and sl["min_obstacle_distance_m"] >= 0.25, sl
    assert av["enabled"] and av["time_at_limit_s"] > 1.0 and av["scans_used"] > 100, av
    assert sl["final_mode"] in ("idle", "landed") and not sl["armed"], sl["transitions"]
    # the scans went down the link (wire v4) within the budget, and reached the master
    # rebuilt; nothing of them was refused. The session's byte rate counts the seconds
    # before the sensor started too, so the budget is checked on the scanning time.
    wire, scans = sl["sensor"]["wire"], s["scans"]
    scanning_s = sl["sensor"]["scans"] / sl["sensor"]["rate_hz"]
    print(f"    scans: {s['scan_bytes_per_s']} B/s of {s['bytes_per_s_down']} down "
          f"({s['bytes_per_s_down_without_scans']} without), "
          f"{wire['bytes_sent'] / scanning_s:.0f} B/s while scanning; {scans}; slave {wire}")
    assert wire["scans_sent"] >= 0.9 * sl["sensor"]["scans"], wire  # scan2d fits whole
    assert scans["scans_complete"] >= wire["scans_sent"] - 2 and scans["chunks_rejected"] == 0
    assert s["scan_bytes_per_s"] <= wire["bytes_sent"] / scanning_s <= 40_000, wire
    assert s["bytes_per_s_down"] == pytest.approx(
        s["scan_bytes_per_s"] + s["bytes_per_s_down_without_scans"], abs=0.2)
    # the master built its map from them (it does not know the world; the test does): it
    # took every scan, and at most 2 % of its occupied voxels are free in the truth
    mp = s["map"]
    acc = logged_map_precision(f.record, "worlds/pillars.toml")
    print(f"    map: {mp}; from the flight log: {acc}")
    assert mp["scans"] >= scans["scans_complete"] - 2 and mp["scans_dropped"] == 0, mp
    assert acc["occupied"] > 200 and acc["precision"] >= 0.98, acc


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    """The four squares of this module, two at a time."""
    return fly_two_at_a_time(request, tmp_path_factory, {
        # the longest first (a 2 m square, held off three pillars)
        "test_the_slave_avoids_the_pillars_the_square_flies_through": with_own_procs(
            lambda procs, d: fly_master(procs, d, seed=13, sets=AVOIDING)),
        "test_clean_link_baseline_square_flight": with_own_procs(
            lambda procs, d: fly_master(procs, d, seed=10)),
        "test_delay_100ms_jitter_20ms_reorder_10pct_flight_completes_without_failsafe":
            with_own_procs(lambda procs, d: fly_master(procs, d, impair=DELAY_REORDER,
                                                       seed=11)),
        "test_twenty_percent_random_loss_flight_completes_without_failsafe": with_own_procs(
            lambda procs, d: fly_master(procs, d, impair=LOSS, seed=12,
                                        sets=(*SHORT_SQUARE, *PILLARS_AND_SCANNER,
                                              NO_SLAVE_AVOIDANCE))),
    })
