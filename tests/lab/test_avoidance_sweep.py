"""The offline avoidance sweep (lab/avoidance.py), small, and its kernels against the live
objects they re-state (lab/avoidance_kernels.py): the master's avoidance in the virtual
drone, the slave's bins and limit, the contacts, the sensor's schedule. The full run is
1000 pilots (docs/world.md, "The offline avoidance sweep")."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.config import ConfigFile
from common.models.state import make_state
from common.sim import kernels as kern
from common.sim.beginner import BeginnerPilot
from common.world.geometry import O_SIZE
from common.world.sensor import PRESETS, RangeSensor
from common.world.world import World

pytestmark = pytest.mark.skipif(not kern.HAVE_NUMBA, reason="the sweep needs numba")

CF = ConfigFile.load("configs/default.toml")
ROOM_LO_R, ROOM_HI_R = (-4.0, -4.0, 0.0), (4.0, 4.0, 3.0)
ROW_KEYS = {"seed", "world_seed", "delay_s", "collisions", "min_obstacle_distance_m",
            "min_wall_distance_m", "time_within_safety_s", "min_virtual_obstacle_distance_m",
            "max_outside_box_m", "max_tilt_deg", "min_flying_altitude_m", "rms_error_m",
            "max_error_m", "time_at_limits_s", "map_points", "scans", "first_collision",
            "violations", "collision_free", "inside"}
PILOTS, DURATION_S, SETTLE_S = 2, 2.0, 0.5
#: a cage around the start: four walls 0.24 m beyond the airframe's radius
CAGE = """name = "cage"
[[obstacle]]
kind = "box"
center = [0.6, 0.0, 1.5]
size = [0.2, 1.4, 3.0]
[[obstacle]]
kind = "box"
center = [-0.6, 0.0, 1.5]
size = [0.2, 1.4, 3.0]
[[obstacle]]
kind = "box"
center = [0.0, 0.6, 1.5]
size = [1.0, 0.2, 3.0]
[[obstacle]]
kind = "box"
center = [0.0, -0.6, 1.5]
size = [1.0, 0.2, 3.0]
"""


def run(tmp: Path, *args: str) -> tuple[int, dict[str, Any]]:
    from lab.avoidance import main

    out = tmp / "avoidance.json"
    rc = main(["--pilots", str(PILOTS), "--duration-s", str(DURATION_S), "--settle-s",
               str(SETTLE_S), "--seed", "7", "--workers", "1", "--no-progress",
               "--out", str(out), *args])
    return rc, (json.loads(out.read_text()) if rc == 0 else {})


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    d = tmp_path_factory.mktemp("avoidance")
    fig = d / "avoidance.png"
    rc, data = run(d, "--fig", str(fig))
    assert rc == 0
    return data, fig


# --------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------
def test_the_file_has_one_row_per_pilot_and_delay_with_every_field(sweep: tuple) -> None:
    from lab.avoidance import world_seed_of

    data, fig = sweep
    rows = data["flights"]
    assert {(r["seed"], r["delay_s"]) for r in rows} == \
        {(s, d) for s in range(7, 7 + PILOTS) for d in (0.0, 0.25)}
    for r in rows:
        assert set(r) == ROW_KEYS, set(r) ^ ROW_KEYS
        assert r["world_seed"] == world_seed_of(r["seed"])
        for k in ("min_obstacle_distance_m", "rms_error_m", "max_tilt_deg",
                  "min_virtual_obstacle_distance_m"):
            assert isinstance(r[k], float) and math.isfinite(r[k]), (k, r)
        assert r["collisions"] == 0 and r["first_collision"] is None
        # scan2d at 10 Hz: one a 0.1 s, the last one due just past the last tick
        assert r["scans"] == round((DURATION_S + SETTLE_S) * 10) - 1
        assert r["map_points"] > 100                           # the master mapped things
        assert {"avoidance", "box", "tilt"} <= set(r["time_at_limits_s"]["slave"])
        assert "obstacle" in r["time_at_limits_s"]["virtual"]
    s = data["summary"]
    assert s["all"]["flights"] == 2 * PILOTS and set(s["by_delay"]) == {"0", "0.25"}
    assert s["all"]["collision_free"] == sum(r["collision_free"] for r in rows)
    assert {"min", "p1", "p50"} <= set(s["all"]["min_obstacle_distance_m"])
    assert s["wall_time_s"] > 0 and s["colliding"] == []
    assert fig.stat().st_size > 20_000


def test_each_pilot_has_its_own_world(sweep: tuple) -> None:
    from lab.avoidance import Remote, load_world
    from lab.envelope import Plant

    data, _ = sweep
    plant, remote = Plant.from_config(CF), Remote.from_config(CF)
    seeds = sorted({r["world_seed"] for r in data["flights"]})
    assert len(seeds) == PILOTS
    worlds = [load_world(remote, plant, s, 1.0) for s in seeds]
    assert worlds[0].packed.shape == (25, O_SIZE)
    assert not np.array_equal(worlds[0].packed, worlds[1].packed)


def test_with_the_avoidance_off_a_flight_into_an_obstacle_is_a_collision(
        tmp_path: Path) -> None:
    """The check can fail: in a cage around the start, the beginner hits a wall of it."""
    world = tmp_path / "cage.toml"
    world.write_text(CAGE)
    rc, data = run(tmp_path, "--world", str(world), "--avoidance", "off", "--delays", "0")
    assert rc == 0
    rows = data["flights"]
    assert all(r["collisions"] >= 1 for r in rows), rows
    for r in rows:
        assert not r["collision_free"] and not r["inside"]
        assert "collision" in r["violations"] and r["min_obstacle_distance_m"] < 0.0
        assert r["first_collision"]["with"].startswith("obstacle ")
    assert data["summary"]["all"]["fraction_collision_free"] == 0.0
    assert len(data["summary"]["colliding"]) == PILOTS


@pytest.mark.slow
@pytest.mark.untimed
def test_beginners_between_the_pillars_at_250ms_keep_half_the_safety_distance(
        tmp_path: Path) -> None:
    """60 seeded beginners, all four sticks for 60 s, in ``pillars`` (the live flights'
    world) at 250 ms: none comes within half the safety distance, none touches. Five of
    these 60 came within 0.25 m (the nearest 0.164 m) before the slave's speed left
    room for its reaction and its cuts were scaled down where they did not meet every
    sector's bound (docs/world.md, "Avoidance on the slave")."""
    world = tmp_path / "pillars.toml"
    world.write_text(Path("configs/worlds/pillars.toml").read_text()
                      + "\n[random]\nseed = 1\ncount = 0\n")
    from lab.avoidance import main

    out = tmp_path / "pillars.json"
    assert main(["--pilots", "60", "--delays", "0.25", "--world", str(world), "--workers",
                 "1", "--no-progress", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["flights"]
    half = 0.5 * CF.section("world").float("safety_distance_m")
    near = sorted((r["min_obstacle_distance_m"], r["seed"]) for r in rows)
    assert len(rows) == 60 and all(r["collisions"] == 0 for r in rows), near[:5]
    assert near[0][0] >= half, near[:5]


@pytest.mark.slow
@pytest.mark.untimed
def test_a_fast_diagonal_descent_onto_a_top_ahead_and_below_is_held_off(
        tmp_path: Path) -> None:
    """Pilot 494 of the clutter sweep at 250 ms, with a master as strict as the slave
    (blend 0.5 m/s, delay 0.4 s): at 4.2 s, 2.1 m/s ahead and 0.9 m/s down, it dives
    toward the edge of a top that lies more than ``band_m`` below it, outside the
    vertical's cone, which no sector counted: before the returns neither bound counts
    bounded the horizontal reference (slave.avoidance.hole_bounds), it touched that
    edge."""
    from lab.avoidance import main

    out = tmp_path / "dive.json"
    assert main(["--pilots", "1", "--seed", "494", "--delays", "0.25", "--workers", "1",
                 "--no-progress", "--out", str(out),
                 "--set", "master_avoidance.blend_speed_m_s=0.5",
                 "--set", "master_avoidance.delay_s=0.4"]) == 0
    (row,) = json.loads(out.read_text())["flights"]
    half = 0.5 * CF.section("world").float("safety_distance_m")
    assert row["collisions"] == 0, row
    assert row["min_obstacle_distance_m"] >= half, row


@pytest.mark.parametrize(("args", "message"), [
    (["--pilots", "0"], "--pilots and --batch must be >= 1"),
    (["--batch", "0"], "--pilots and --batch must be >= 1"),
    (["--delays", "0,abc"], "--delays must be numbers"),
    (["--delays", "-0.1"], "--delays must be finite and >= 0"),
    (["--delays", "0,0"], "must not repeat"),
    (["--duration-s", "0"], "--duration-s must be > 0"),
    (["--settle-s", "nan"], "--settle-s must be >= 0"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--world", "nowhere.toml"], "world file not found: nowhere.toml"),
    (["--set", "vehicle.mass_kg=-1"], "mass_kg"),
])
def test_bad_arguments_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                               args: list[str], message: str) -> None:
    rc, _ = run(tmp_path, *args)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("avoidance: ") and message in err and "\n" not in err, err


def test_a_bad_world_is_refused_naming_the_entry(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[obstacle]]\nkind = "box"\ncenter = [0.2, 0.0, 0.5]\n'
                   'size = [0.2, 0.2, 1.0]\n')
    rc, _ = run(tmp_path, "--world", str(bad))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "obstacle 1" in err and "overlaps the start" in err, err


# --------------------------------------------------------------------------------------
# The kernels against the objects they re-state
# --------------------------------------------------------------------------------------
def test_the_virtual_kernel_flies_as_the_virtual_drone_with_its_avoidance() -> None:
    """1.5 s of a beginner toward the pillars: the batched step with the master's bins
    (lab.avoidance_kernels) against master.virtual_drone.VirtualDrone with its
    ObstacleAvoidance, the same points; the bins acted."""
    from common.control.envelope_governor import F_OBSTACLE, Walls, pack_governor
    from common.control.obstacle_avoidance import inside_room
    from common.maths.frames import vector_r_to_v
    from common.models.quaternion_model import QuaternionModel
    from common.sim import virtual_kernels as vk
    from lab import avoidance_kernels as ak
    from master.build import build_drone
    from tests.support.world_points import world_cells

    pts_r = world_cells("pillars")
    drone = build_drone(CF)
    av = drone.avoidance
    assert av is not None and drone.envelope is not None
    av.set_source(lambda: pts_r)
    start = (1.2, 1.2, 0.0)          # V: next to the pillar at (2, 0) in R
    drone.reset(start)
    drone.armed = True
    p, ws = drone.params, drone.workspace
    t_max = drone.pid.thrust_max_N
    assert drone.governor is not None
    G = np.array(pack_governor(drone.envelope, Walls.of(ws, drone.envelope.box_margin_m),
                               drone.pid.gains, t_max, drone.governor.config,
                               av.governor_terms()), float)
    K = vk.pack_virtual(drone.pid.gains, p.mass_kg, p.g, t_max, ws)
    P = kern.pack_parameters(QuaternionModel.from_params(p, up="y"))
    w = vk.empty_work(1)
    X = np.zeros((1, 13))
    X[0, :3], X[0, 6] = start, 1.0
    pts_v = inside_room(vector_r_to_v(pts_r), ws, av.cfg.room_margin_m)
    MAP = np.ascontiguousarray(pts_v[None])
    N_MAP = np.array([len(pts_v)])
    N_READ, NB, T = np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1)
    CLOCK = np.full((1, 2), -math.inf)
    BQ = np.zeros((1, av.cfg.bins + 2, 3))
    avp = np.array([1.0, av.cfg.bins_period_s, av.cfg.points_period_s, av.cfg.bins,
                    av.cfg.range_m])
    pilot = BeginnerPilot(seed=3, duration_s=1.5)
    acted = 0
    for i in range(1500):
        s = pilot.sticks_at(i * 1e-3)
        s = type(s)(roll=s.roll, pitch=s.pitch, yaw=s.yaw, thrust=0.3)
        drone.step(s, 1e-3)
        U = np.array([[s.roll, s.pitch, s.yaw, s.thrust]])
        ak.virtual_known_step_batch(X, w["Z"], w["I"], U, np.ones(1, np.bool_), G, K, P,
                                    1e-3, 1, w["W"], w["TAL"], w["S"], w["O"], T, MAP, N_MAP,
                                    N_READ, CLOCK, BQ, NB, avp)
        np.testing.assert_allclose(X[0], drone.state, atol=1e-7, err_msg=f"step {i}")
        np.testing.assert_allclose(BQ[0, :NB[0]], av.bins_v, atol=0)
        acted += bool(drone.limits & F_OBSTACLE)
    assert acted > 50, acted


def _scan_world() -> World:
    return World.load("configs/worlds/pillars.toml", ROOM_LO_R, ROOM_HI_R)


def test_the_vertical_gaps_fold_as_the_slaves_vertical_gaps() -> None:
    """A drone flying over and beside the pillars, tilted, scan after scan (ring slots
    reused, older scans forgotten after memory_s): the same (d_up, d_down), and the same
    sectors with the remembered returns folded in."""
    from lab import avoidance_kernels as ak
    from slave.avoidance import ROOM_TOLERANCE_M, ObstacleBins, VerticalGaps

    world = _scan_world()
    sensor = RangeSensor(PRESETS["scan2d"], world, seed=2)
    live = VerticalGaps(0.76, world.room_lo, world.room_hi, 0.25, 0.5)
    n_b = sensor.rays_per_scan
    mem_p, mem_t = np.full((4, n_b, 3), np.nan), np.full(4, -math.inf)
    out = np.empty(3)
    rng = np.random.default_rng(3)
    seen = tightened = holes = 0
    for k in range(12):
        x = make_state((1.6 + 0.05 * k, 0.5, 0.3 + (0.3 * k) % 2.4))
        c, s = math.cos(0.3 * rng.uniform(-1, 1)), math.sin(0.3 * rng.uniform(-1, 1))
        x[6:10] = [c, s, 0.0, 0.0] if k % 2 else [c, 0.0, s, 0.0]
        x[6:10] /= np.linalg.norm(x[6:10])
        scan = sensor.scan(x)
        t = 0.1 * k
        live.update(scan, t, x[:3])
        ak.fold_vertical(scan.origins_r, scan.directions_r, scan.ranges_m, t, x[0], x[1], x[2],
                         np.asarray(world.room_lo), np.asarray(world.room_hi), 0.76, 0.25,
                         mem_p, mem_t, k % 4, out)
        assert (out[0], out[1]) == (live.up, live.down), k
        seen += math.isfinite(out[0]) + math.isfinite(out[1])
        # the returns neither counts, the nearest NH_MAX: the same set
        hp, hd = np.full((ak.NH_MAX, 3), np.nan), np.empty(ak.NH_MAX)
        nh = ak.select_hole_points(mem_p, mem_t, t, 0.25, x[0], x[1], x[2], 0.5, 0.76, hp, hd)
        assert nh == len(live.holes), k
        np.testing.assert_array_equal(np.sort(hp[:nh], axis=0), np.sort(live.holes, axis=0))
        holes += nh
        # the sectors with the remembered returns folded in, as Avoidance.sensed does
        bins = ObstacleBins(72, 0.5, False, (world.room_lo[2], world.room_hi[2]))
        bins.update(scan, t, x[:3], live.points)
        bd = np.empty(72)
        ak.fold_scan(scan.origins_r, scan.directions_r, scan.ranges_m, scan.limits_m,
                     x[0], x[1], x[2], 72,
                     0.5, bins.u, bd, False, np.empty((2, 72)),
                     world.room_lo[2] + ROOM_TOLERANCE_M, world.room_hi[2] - ROOM_TOLERANCE_M)
        alone = bd.copy()
        ak.fold_remembered(mem_p, mem_t, t, 0.25, x[0], x[1], x[2], 0.5, bins.u, bd)
        np.testing.assert_allclose(bd, bins.d, rtol=0, atol=1e-12, equal_nan=True,
                                   err_msg=f"scan {k}")
        tightened += int(np.sum(bd < alone))
    assert seen > 3, seen
    assert tightened > 5, tightened  # the memory bounded sectors the scan alone did not
    assert holes > 20, holes


def test_the_limit_cuts_the_reference_as_the_slaves_avoidance() -> None:
    """Random references, states and sector distances (free, no data, near): the same
    cuts. Distinct allowed values only: where several sectors allow exactly as much
    (e.g. 0, no data beside no data), which is cut first is decided by rounding, in
    numpy's matmul and in the kernel alike, and may differ."""
    from lab import avoidance_kernels as ak
    from slave.avoidance import AvoidanceConfig, ObstacleBins, limit_reference
    from slave.reference import RefR

    rng = np.random.default_rng(5)
    u = ObstacleBins(72, 0.5).u
    cut = 0
    for go in (False, True):
        cfg = AvoidanceConfig(enabled="on", go_no_data=go)
        sp = np.zeros(ak.SP_SIZE)
        sp[ak.SP_DISTANCE], sp[ak.SP_DELAY], sp[ak.SP_BRAKE] = (cfg.distance_m, cfg.delay_s,
                                                              cfg.brake_accel_m_s2)
        sp[ak.SP_GO_NO_DATA], sp[ak.SP_RADIUS] = float(go), 0.26
        box_z = (0.3, 2.5)
        sp[ak.SP_BOX_LO_Z], sp[ak.SP_BOX_HI_Z] = box_z
        sp[ak.SP_REACTION] = cfg.reaction_s
        for _ in range(200):
            x = make_state(rng.uniform(-2, 2, 3))
            x[3:6] = rng.normal(0, 0.3, 3)
            d = rng.uniform(2.5, 4.0, 72)
            d[rng.random(72) < 0.2] = np.inf
            if go:
                d[rng.random(72) < 0.2] = np.nan
            else:
                d[rng.integers(72)] = np.nan
            ref = RefR(x[:3] + rng.normal(0, 2, 3), rng.normal(0, 3, 3),
                       np.array([1.0, 0, 0, 0]))
            up_down = tuple(rng.choice([math.inf, rng.uniform(0.3, 2.5)]) for _ in range(2))
            want, changed = limit_reference(ref, x, d, u, cfg, 0.26, up_down, box_z)
            row = np.concatenate([ref.xi, ref.xi_dot, ref.q_psi])
            got = ak.limit_reference(row, x, d, u, sp, np.empty((4, 72)), *up_down)
            assert got == changed
            np.testing.assert_allclose(row[:3], want.xi, atol=1e-12)
            np.testing.assert_allclose(row[3:6], want.xi_dot, atol=1e-12)
            cut += changed
    assert 50 < cut < 400, cut
    # crowded: every sector near, the drone at rest (distinct allowances, no ties), so
    # the worst-first passes zigzag and the last step scales what is left toward 0
    cfg = AvoidanceConfig(enabled="on")
    scaled = 0
    for _ in range(200):
        x = make_state(rng.uniform(-2, 2, 3))
        d = rng.uniform(0.8, 1.6, 72)
        ref = RefR(x[:3] + rng.normal(0, 2, 3), rng.normal(0, 3, 3), np.array([1.0, 0, 0, 0]))
        want, changed = limit_reference(ref, x, d, u, cfg, 0.26)
        row = np.concatenate([ref.xi, ref.xi_dot, ref.q_psi])
        assert ak.limit_reference(row, x, d, u, sp, np.empty((4, 72))) == changed
        np.testing.assert_allclose(row[:3], want.xi, atol=1e-12)
        np.testing.assert_allclose(row[3:6], want.xi_dot, atol=1e-12)
        w = ref.xi[:2] - x[:2]
        for _ in range(3):  # the passes alone
            over = u @ w - (d - 0.76)
            w = w - max(over.max(), 0.0) * u[int(np.argmax(over))]
        scaled += bool(np.max(u @ w - (d - 0.76)) > 1e-9)  # left infeasible: scaled
    assert scaled > 20, scaled
    # returns that no sector and no vertical gap counts, bounding the horizontal reference
    from tests.slave.test_avoidance import random_limit_case

    held = 0
    for _ in range(300):
        x, ref, d = random_limit_case(rng, 2.0, 0.5, 1.5)
        holes = x[:3] + rng.normal(0, 1.0, (int(rng.integers(1, 12)), 3))
        up_down = (rng.choice([math.inf, rng.uniform(0.3, 2.5)]), math.inf)
        want, changed = limit_reference(ref, x, d, u, cfg, 0.26, up_down, box_z, holes)
        row = np.concatenate([ref.xi, ref.xi_dot, ref.q_psi])
        got = ak.limit_reference(row, x, d, u, sp, np.empty((4, 72)), up_down[0], up_down[1],
                                 holes, len(holes), np.zeros((72 + ak.NH_MAX, 4)))
        assert got == changed
        np.testing.assert_allclose(row[:3], want.xi, atol=1e-12)
        np.testing.assert_allclose(row[3:6], want.xi_dot, atol=1e-12)
        held += changed
    assert held > 100, held


class _Drone:
    """What Contacts.after_step touches of an EmulatedDrone: the state, motors off."""

    def __init__(self, x: np.ndarray) -> None:
        self.state = x.copy()
        self.off = False

    def set_state(self, x: np.ndarray) -> None:
        self.state = np.array(x, float)

    def set_motors_off(self) -> None:
        self.off = True


def test_the_contacts_count_and_resolve_as_the_emulators() -> None:
    from lab import avoidance_kernels as ak
    from slave.collision import Contacts

    world = _scan_world()
    contacts = Contacts(world, 0.26, cut_motors=True, safety_distance_m=0.5)
    sp = np.zeros(ak.SP_SIZE)
    sp[ak.SP_RADIUS], sp[ak.SP_SAFETY], sp[ak.SP_CUT] = 0.26, 0.5, 1.0
    st = ak.new_slave_stats(1)[0]
    # toward the pillar at (2, 0), into it, along it, away; then into the wall at x = 4
    path = [(1.2, 0.0), (1.5, 0.05), (1.68, 0.1), (1.7, 0.2), (1.5, 0.3), (1.0, 0.3),
            (1.6, 0.0), (3.5, 1.0), (3.8, 1.0), (3.0, 1.0)]
    for k, (px, py) in enumerate(path):
        x = make_state((px, py, 1.0))
        x[3:6] = [1.0, -0.5, 0.2]
        d = _Drone(x)
        contacts.after_step(d, 0.002)  # type: ignore[arg-type]  # the parts it touches
        got = x.copy()
        ak.after_step(got, world.packed, world.lo, world.hi, sp, 0.002, 0.01 * k, st,
                      np.empty(3))
        np.testing.assert_allclose(got, d.state, atol=1e-12, err_msg=str(k))
    assert st[ak.ST_COLLISIONS] == contacts.collisions == 3
    assert st[ak.ST_MIN_OBS] == pytest.approx(contacts.min_obstacle_m, abs=1e-12)
    assert st[ak.ST_MIN_WALL] == pytest.approx(contacts.min_wall_m, abs=1e-12)
    assert st[ak.ST_SAFETY_S] == pytest.approx(contacts.time_within_safety_s, abs=1e-12)
    first = int(contacts.events[0]["with"].split()[1]) - 1   # "obstacle K (...)"
    assert st[ak.ST_CRASHED] == 1.0 and st[ak.ST_HIT_WHAT] == first


def test_the_sensor_casts_each_beam_at_its_own_tick_as_the_range_sensor() -> None:
    """Three scans of scan2d at the slave's 500 Hz ticks on a moving drone: the same
    completions, and each completed scan's ranges equal (noise drawn per scan alike)."""
    from lab import avoidance_kernels as ak

    world = _scan_world()
    spec = PRESETS["scan2d"]
    sensor = RangeSensor(spec, world, seed=4)
    beams, limits, phases = spec.beams()
    n = len(beams)
    rng = np.random.default_rng(4)
    draws = [rng.normal(0.0, spec.noise_std_m, n) for _ in range(5)]
    sp = np.zeros(ak.SP_SIZE)
    sp[ak.SP_PERIOD], sp[ak.SP_RANGE_MIN] = 1.0 / spec.rate_hz, spec.range_min_m
    ss = ak.new_sensor_schedule(1)[0]
    lost = np.zeros(n, np.bool_)
    bt, br = np.full(n, np.nan), np.full(n, np.nan)
    bo, bd = np.zeros((n, 3)), np.zeros((n, 3))
    done = 0
    for k in range(160):
        t = k * 0.002
        x = make_state((0.5 + 0.8 * t, -0.3 + 0.5 * t, 1.0 + 0.2 * t))
        want = sensor.advance(t, x)
        got = ak.advance_sensor(t, x, world.packed, world.lo, world.hi, beams, limits,
                                phases, sp, ss, draws[done], lost, bt, bo, bd, br)
        assert got == (want is not None), k
        if want is not None:
            np.testing.assert_allclose(br, want.ranges_m, atol=1e-12)
            np.testing.assert_allclose(bo, want.origins_r, atol=1e-12)
            done += 1
    assert done == 3
