"""The slave's own collision prevention (slave/avoidance.py, docs/world.md).

In-process: the master's reference runs straight through a pillar of the pillars world.
With the 2D scanner and [avoidance] on (a world file's defaults), the drone stops at the
safety distance and never touches it; with both set off, it collides (the same run as
tests/slave/test_collision.py). The
limit cuts only the motion toward an obstacle: sliding along and backing away pass. A
tilted drone's beams that leave the vertical band still prove their sectors free up to
there; the descent onto an obstacle below is bounded as the horizontal, the floor is not
an obstacle."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.models.state import make_state
from common.world.sensor import (
    PRESETS,
    SCAN2D_CONE_AZIMUTHS,
    SCAN2D_CONE_DEG,
    RangeSensor,
    Scan,
    SensorSpec,
    down_cone,
)
from common.world.world import World
from slave.avoidance import (
    ROOM_TOLERANCE_M,
    Avoidance,
    AvoidanceConfig,
    ObstacleBins,
    approach_speed,
    limit_reference,
)
from slave.reference import RefR
from slave.site import load_parts
from tests.slave.test_collision import DEFAULT, PILLAR, R_DRONE, R_PILLAR, WorldSim

SCANNER_ON = ('sensor.preset="scan2d"', 'avoidance.enabled="on"')


def test_with_avoidance_the_drone_stops_at_the_safety_distance_before_the_pillar() -> None:
    sim = WorldSim(*SCANNER_ON)
    sim.fly_through_the_pillar()
    sim.run(4.0)
    s = sim.site.summary()
    p = np.array(sim.positions)
    gap = np.linalg.norm(p[:, :2] - PILLAR, axis=1) - R_PILLAR - R_DRONE
    print(f"\navoidance on: min gap {gap.min():.3f} m, final x {p[-1, 0]:.3f} m, "
          f"at the limit {s['avoidance']['time_at_limit_s']} s")
    assert s["collisions"] == 0 and s["final_mode"] == "flying"
    assert gap.min() > 0.25  # half the 0.5 m safety distance, at least
    assert abs(gap[-1] - 0.5) < 0.15  # parked near the safety distance
    assert s["avoidance"]["time_at_limit_s"] > 1.0 and s["avoidance"]["scans_used"] > 50


def test_without_avoidance_the_same_flight_collides() -> None:
    sim = WorldSim('sensor.preset="scan2d"', 'avoidance.enabled="off"')
    sim.fly_through_the_pillar()
    sim.run(1.0)
    assert sim.site.summary()["collisions"] == 1


def test_by_default_a_world_brings_the_scanner_and_the_avoidance_and_no_collision() -> None:
    """The world file alone, the [sensor] and [avoidance] defaults ("auto"): the same
    flight as with both set on (tests/slave/test_world_auto.py has the resolution)."""
    sim = WorldSim()
    sim.fly_through_the_pillar()
    sim.run(1.0)
    s = sim.site.summary()
    assert s["sensor"]["preset"] == "scan2d" and s["avoidance"]["enabled"] is True
    assert s["collisions"] == 0 and s["final_mode"] == "flying"
    assert s["min_obstacle_distance_m"] > 0.25, s["min_obstacle_distance_m"]


def test_the_pilot_backs_away_and_slides_along_an_obstacle() -> None:
    cfg = AvoidanceConfig(enabled="on")
    bins = ObstacleBins(72, 0.5)
    x = make_state((0.0, 0.0, 1.0))
    d = np.full(72, np.inf)
    d[0] = R_DRONE + 0.5 + 0.1  # an obstacle 0.1 m beyond the safety distance, along +x
    ahead = RefR(np.array([1.0, 0.3, 1.0]), np.array([2.0, 0.5, 0.0]), np.array([1.0, 0, 0, 0]))
    out, changed = limit_reference(ahead, x, d, bins.u, cfg, R_DRONE)
    assert changed and out.xi[:2] @ bins.u[0] == pytest.approx(0.1)  # stops in front
    assert out.xi[1] == pytest.approx(0.3, abs=0.05)  # along it: kept (bar the 2.5° bin tilt)
    assert out.xi_dot[1] == pytest.approx(0.5, abs=0.1)
    assert out.xi_dot[:2] @ bins.u[0] <= approach_speed(0.1, 2.5, cfg.reaction_s) + 1e-9
    assert approach_speed(0.1, 2.5, cfg.reaction_s) < np.sqrt(2 * 2.5 * 0.1) - 0.2
    back = RefR(np.array([-1.0, 0.0, 1.0]), np.array([-2.0, 0.0, 0.0]), ahead.q_psi)
    assert limit_reference(back, x, d, bins.u, cfg, R_DRONE) == (back, False)
    free = np.full(72, np.inf)
    assert limit_reference(ahead, x, free, bins.u, cfg, R_DRONE) == (ahead, False)


def _sector_distances(u: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Each sector's distance to the nearest of some circles around the drone at 0."""
    d = np.full(len(u), np.inf)
    for c, r in zip(centres, radii, strict=True):
        b = u @ c
        disc = b * b - (c @ c - r * r)
        hit = (disc > 0) & (b > 0)
        d = np.where(hit, np.minimum(d, b - np.sqrt(np.where(hit, disc, 0.0))), d)
    return d


def test_between_obstacles_no_lead_and_no_speed_is_left_toward_any_of_them() -> None:
    """Two to four obstacles around the drone (a pillar and a wall, a corner), some
    within the safety distance: the worst-first cuts zigzag between them, and the
    reference they leave must still lead toward no sector by more than it allows, nor
    move toward it faster. Before the last step of cut_toward (scaling what is left
    toward 0), up to 0.35 m of lead into a pillar was left (the offline sweep's pillars
    at 250 ms, seed 202; here 1,000 random rooms)."""
    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    rng = np.random.default_rng(11)
    worst_lead = worst_speed = -math.inf
    cut = 0
    for _ in range(1000):
        n = int(rng.integers(2, 5))
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = rng.uniform(0.1, 1.5, n)
        dist = rad + rng.uniform(0.35, 1.2, n)
        d = _sector_distances(u, np.stack([np.cos(ang), np.sin(ang)], 1) * dist[:, None], rad)
        x = make_state((0.0, 0.0, 1.5))
        x[3:5] = rng.normal(0, 0.7, 2)
        ref = RefR(np.array([*rng.normal(0, 1.5, 2), 1.5]), np.array([*rng.normal(0, 2, 2), 0]),
                   np.array([1.0, 0, 0, 0]))
        out, changed = limit_reference(ref, x, d, u, cfg, R_DRONE)
        cut += changed
        gap = d - R_DRONE - cfg.distance_m
        v_i = u @ x[3:5]
        allowed_lead = np.maximum(gap - np.maximum(v_i, 0) * cfg.delay_s, 0)
        allowed_speed = approach_speed(gap, cfg.brake_accel_m_s2, cfg.reaction_s)
        worst_lead = max(worst_lead, float(np.max(u @ (out.xi[:2] - x[:2]) - allowed_lead)))
        worst_speed = max(worst_speed, float(np.max(u @ out.xi_dot[:2] - allowed_speed)))
    assert cut > 500
    assert worst_lead <= 1e-9 and worst_speed <= 1e-9, (worst_lead, worst_speed)


def test_no_data_means_no_motion_unless_allowed() -> None:
    bins = ObstacleBins(72, 0.5)
    x = make_state((0.0, 0.0, 1.0))
    ref = RefR(np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))
    none = np.full(72, np.nan)
    out, _ = limit_reference(ref, x, none, bins.u, AvoidanceConfig(enabled="on"), R_DRONE)
    assert np.allclose(out.xi[:2], 0.0, atol=1e-9) and np.allclose(out.xi_dot[:2], 0.0)
    go = AvoidanceConfig(enabled="on", go_no_data=True)
    assert limit_reference(ref, x, none, bins.u, go, R_DRONE) == (ref, False)


def test_avoidance_without_a_sensor_is_refused() -> None:
    cf = ConfigFile.load(DEFAULT).with_overrides(['avoidance.enabled="on"'])
    with pytest.raises(ConfigError, match=r"avoidance\.enabled needs a range sensor"):
        load_parts(cf)


# --------------------------------------------------------------------------------------
# Free space carved along the rays in the band; the vertical from what is seen below
# --------------------------------------------------------------------------------------
ROOM_LO, ROOM_HI = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0])
#: a low box (top at 0.8 m) at x = 2, on the floor
LOW_BOX = """name = "low box"
[[obstacle]]
kind = "box"
center = [2.0, 0.0, 0.4]
size = [0.8, 0.8, 0.8]
"""


def _tilted(pos: tuple[float, float, float], pitch_rad: float) -> np.ndarray:
    """A hovering state at ``pos`` pitched nose down by ``pitch_rad`` (about y_r)."""
    x = make_state(pos)
    x[6:10] = [np.cos(pitch_rad / 2), 0.0, np.sin(pitch_rad / 2), 0.0]
    return x


#: scan2d without its down cone's 70° ring: its up and down rangers, and the cone's other
#: rings (20° and 40°)
assert SCAN2D_CONE_DEG[-1] == 70.0
SCAN2D_NO_LOW_RING = replace(PRESETS["scan2d"], rangers=(
    *PRESETS["scan2d"].rangers[:2], *down_cone(SCAN2D_CONE_DEG[:-1], SCAN2D_CONE_AZIMUTHS)))


def _scan(world_toml: str | None, x: np.ndarray, tmp_path: Path,
          spec: SensorSpec = PRESETS["scan2d"]) -> Scan:
    world = World.empty(ROOM_LO, ROOM_HI)
    if world_toml is not None:
        f = tmp_path / "w.toml"
        f.write_text(world_toml)
        world = World.load(f, ROOM_LO, ROOM_HI)
    return RangeSensor(spec, world, seed=0).scan(x)


def test_a_tilted_drones_beams_leaving_the_band_prove_their_sectors_free_up_to_there(
        tmp_path: Path) -> None:
    """Pitched 20° in the empty room at 1.5 m, the scanner's front beams meet the floor
    ~4 m out, far below the band: no return in it, yet each proves its sector free to
    where it leaves the band, band_m / tan 20° ≈ 1.37 m (behind: rising toward the
    ceiling alike, but for the down cone's 70° ring, level there at this pitch, which saw
    nothing within its 4 m: free to 4 m, not beyond; the level side beams see the walls).
    No sector is without data, and the pilot may still fly forward (before the carving:
    forward was refused)."""
    cfg = AvoidanceConfig(enabled="on")
    pitch = np.radians(20.0)
    x = _tilted((0.0, 0.0, 1.5), pitch)
    bins = ObstacleBins(72, 0.5)
    bins.update(_scan(None, x, tmp_path), 0.0, x[:3])
    assert not np.isnan(bins.d).any()
    ahead = bins.d[[0, 71]]                        # the sectors either side of +x
    assert ahead == pytest.approx(0.5 / np.tan(pitch), rel=0.02)
    assert bins.d[35] == pytest.approx(0.5 / np.tan(pitch), rel=0.02)  # behind: up
    assert bins.d[36] == pytest.approx(4.0, abs=0.01)  # the 70° ring's level beam: 4 m
    assert bins.d[[17, 18, 53, 54]] == pytest.approx(4.0, abs=0.1)   # the sides: level, walls
    fwd = RefR(np.array([0.3, 0.0, 1.5]), np.array([0.5, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))
    assert limit_reference(fwd, x, bins.d, bins.u, cfg, R_DRONE) == (fwd, False)
    far = RefR(np.array([1.0, 0.0, 1.5]), np.array([3.0, 0.0, 0.0]), fwd.q_psi)
    out, changed = limit_reference(far, x, bins.d, bins.u, cfg, R_DRONE)
    room = 0.5 / np.tan(pitch) - R_DRONE - cfg.distance_m
    assert changed and out.xi[0] == pytest.approx(room, abs=0.02)  # stops short of it
    assert out.xi_dot[0] == pytest.approx(approach_speed(room, 2.5, cfg.reaction_s), abs=0.05)


def test_the_drone_is_kept_from_coming_down_onto_an_obstacle_below_not_onto_the_floor(
        tmp_path: Path) -> None:
    """Level at 1.5 m over a box whose top is at 0.8 m: the scanner passes over it and
    the down ranger sees its top 0.7 m below, within the 0.76 m of radius + distance:
    no further descent (climbing passes). Over the floor, the floor is not an obstacle:
    the same descent passes. Moved on beside the box, its top, remembered, still bounds
    the descent while it lies within radius + distance of the drone's vertical."""
    cfg = AvoidanceConfig(enabled="on")
    av = Avoidance(cfg, R_DRONE, ROOM_LO, ROOM_HI)
    x = make_state((2.0, 0.0, 1.5))
    av.sensed(_scan(LOW_BOX, x, tmp_path), 0.0, x)
    assert av.vertical.down == pytest.approx(0.7, abs=0.03)
    assert av.vertical.up == math.inf                          # the ceiling is the room's
    down = RefR(np.array([2.0, 0.0, 1.2]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0, 0, 0]))
    out = av.limit(down, x, 0.01, 0.002)
    assert out.xi[2] == pytest.approx(1.5) and out.xi_dot[2] == 0.0
    up = RefR(np.array([2.0, 0.0, 1.8]), np.array([0.0, 0.0, 1.0]), down.q_psi)
    assert av.limit(up, x, 0.01, 0.002) is up
    # beside the box (its edge 0.3 m away): the down ranger sees the floor, the top stays
    x2 = make_state((2.7, 0.0, 1.5))
    av.sensed(_scan(LOW_BOX, x2, tmp_path), 0.1, x2)
    assert av.vertical.down == pytest.approx(0.7, abs=0.03)
    assert av.limit(down, x2, 0.11, 0.002) is not down
    # over the floor alone: the floor return does not bound the landing-like descent
    fresh = Avoidance(cfg, R_DRONE, ROOM_LO, ROOM_HI)
    x0 = make_state((-2.0, 0.0, 1.5))
    fresh.sensed(_scan(LOW_BOX, x0, tmp_path), 0.0, x0)
    assert fresh.vertical.down == math.inf
    assert fresh.limit(down, x0, 0.01, 0.002) is down


def test_the_descent_brakes_to_stop_at_the_safety_distance_above_an_obstacle() -> None:
    """The vertical law is the horizontal one: lead ≤ max(g − v τ, 0), speed ≤
    sqrt(2 a_b g), g = d_down − r − distance_m, only toward the obstacle."""
    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    x = make_state((0.0, 0.0, 2.0))
    x[5] = -0.5                                      # coming down at 0.5 m/s
    free = np.full(72, np.inf)
    d_down = R_DRONE + cfg.distance_m + 0.6          # 0.6 m of room left
    ref = RefR(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -2.0]), np.array([1.0, 0, 0, 0]))
    out, changed = limit_reference(ref, x, free, u, cfg, R_DRONE, (math.inf, d_down))
    assert changed
    assert out.xi[2] == pytest.approx(2.0 - (0.6 - 0.5 * cfg.delay_s))
    assert out.xi_dot[2] == pytest.approx(-np.sqrt(2 * cfg.brake_accel_m_s2 * 0.6))
    assert np.array_equal(out.xi[:2], ref.xi[:2])
    assert limit_reference(ref, x, free, u, cfg, R_DRONE, (d_down, math.inf)) == (ref, False)


def test_a_cut_off_reference_coming_back_up_does_not_lift_the_drone() -> None:
    """Inside the safety distance above a top (no room left), the pilot's reference 1.2 m
    below climbing back at 1 m/s: the descent is cut (the reference at the drone) and so
    is its upward speed, which there is the reference coming back, not a way out (kept,
    it lifted the drone with nothing pulling it back: held at its own height each tick,
    beside a top the cone saw, the sweep's drones climbed into the ceiling). Above the
    box's top the reference comes down to it, without that speed either."""
    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    free = np.full(72, np.inf)
    x = make_state((0.0, 0.0, 2.0))
    d_down = R_DRONE + cfg.distance_m - 0.05
    ref = RefR(np.array([0.0, 0.0, 0.8]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0, 0]))
    out, changed = limit_reference(ref, x, free, u, cfg, R_DRONE, (math.inf, d_down))
    assert changed and out.xi[2] == pytest.approx(2.0) and out.xi_dot[2] == 0.0
    x[2] = 2.6
    out, _ = limit_reference(ref, x, free, u, cfg, R_DRONE, (math.inf, d_down), (0.3, 2.5))
    assert out.xi[2] == pytest.approx(2.5) and out.xi_dot[2] == 0.0
    above = RefR(np.array([0.0, 0.0, 2.8]), np.array([0.0, 0.0, 1.0]), ref.q_psi)
    assert limit_reference(above, x, free, u, cfg, R_DRONE, (math.inf, d_down)) == (above,
                                                                                    False)


def test_the_box_wins_over_the_vertical_bound() -> None:
    """Above the box's top with an obstacle just below (no room left), the reference may
    still come down to the box's top: held at the drone, it would drift on into the
    ceiling (as the sweep's drones did before this)."""
    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    x = make_state((0.0, 0.0, 2.7))
    free = np.full(72, np.inf)
    ref = RefR(np.array([0.0, 0.0, 2.3]), np.array([0.0, 0.0, -0.5]), np.array([1.0, 0, 0, 0]))
    out, changed = limit_reference(ref, x, free, u, cfg, R_DRONE, (math.inf, 0.5), (0.3, 2.5))
    assert changed and out.xi[2] == pytest.approx(2.5) and out.xi_dot[2] == 0.0
    held, _ = limit_reference(ref, x, free, u, cfg, R_DRONE, (math.inf, 0.5))
    assert held.xi[2] == pytest.approx(2.7)                   # without the box: held


def test_a_steep_beam_leaving_the_band_early_does_not_hide_a_level_ones_free_space(
        tmp_path: Path) -> None:
    """Pitched 35°, the up ranger leans 35° forward: it counts as a horizontal beam (within
    60°) and leaves the band 0.35 m out; the scanner's beams of the same sector prove it
    free to band_m / tan 35° ≈ 0.71 m: the sector's distance is the farthest proof."""
    pitch = np.radians(35.0)
    x = _tilted((0.0, 0.0, 1.5), pitch)
    bins = ObstacleBins(72, 0.5)
    bins.update(_scan(None, x, tmp_path), 0.0, x[:3])
    assert bins.d[0] == pytest.approx(0.5 / np.tan(pitch), rel=0.02)


@pytest.mark.parametrize("avoidance", ["on", "off"])
def test_the_walls_brake_the_drone_before_the_boxs_margin(avoidance: str) -> None:
    """A reference run at 1 m/s out through a wall of the empty room: with the avoidance
    the walls' returns stop the drone r + distance_m (0.76 m) from the wall, before the
    box's margin (0.5 m), which stops it without. Leaving the walls to the box alone was
    tried: a beginner's drone overshoots that margin, and 471 of the 2000 flights of the
    offline sweep touched a wall (3 with the walls braking)."""
    from tests.slave.test_own_box import HostileSim

    sim = HostileSim('world.file="worlds/empty.toml"', 'sensor.preset="scan2d"',
                     f'avoidance.enabled="{avoidance}"')
    goal, speed = np.array([0.0, 1.0, 1.0]), np.zeros(3)
    sim.target = lambda _t: (goal, speed)
    sim.fly()
    wall_x = sim.hi_r[0]
    for k in range(1, 601):  # x from 0 to 6 m: through the wall at 4 m
        goal = np.array([0.01 * k, 1.0, 1.0])
        speed = np.array([1.0, 0.0, 0.0])
        sim.run(0.01)
    speed = np.zeros(3)
    sim.run(2.0)
    s = sim.site.summary()
    gap = wall_x - sim.site.vehicle.state[0]
    print(f"\navoidance {avoidance}: the drone's centre {gap:.3f} m from the wall")
    assert s["collisions"] == 0 and s["final_mode"] == "flying"
    if avoidance == "on":
        assert 0.65 < gap < 0.80, gap  # r + distance_m, less the bins' 2.5° tilt
    else:
        assert 0.45 < gap < 0.55, gap  # the box's margin


BOX_BELOW = """
[[obstacle]]
kind = "box"
center = [2.0, 0.0, 0.8]
size = [1.0, 1.0, 1.6]
"""


def test_a_top_just_below_the_drone_that_a_tilted_scan_showed_still_bounds_the_way_over(
        tmp_path: Path) -> None:
    """At 1.8 m, 0.9 m from a box whose top is at 1.6 m (the 0.26 m sphere would strike
    its edge): pitched 20° toward it, the scanner's front beams meet its face at ~1.47 m,
    in the band, and bound the sector. Level again, the beams pass over the top; the
    remembered returns keep that sector bounded (before, it was free to the far wall and
    a reference over the box passed). Without the down cone's 70° ring, which sees such
    a face level (below), the memory alone holds it."""
    cfg = AvoidanceConfig(enabled="on")
    av = Avoidance(cfg, R_DRONE, ROOM_LO, ROOM_HI)
    tilted = _tilted((0.6, 0.0, 1.8), np.radians(20.0))
    av.sensed(_scan(BOX_BELOW, tilted, tmp_path, SCAN2D_NO_LOW_RING), 0.0, tilted)
    assert av.bins.d[[0, 71]] == pytest.approx(0.9, abs=0.05)
    level = make_state((0.6, 0.0, 1.8))
    scan = _scan(BOX_BELOW, level, tmp_path, SCAN2D_NO_LOW_RING)
    alone = ObstacleBins(72, 0.5, False)
    alone.update(scan, 0.1, level[:3])
    assert (alone.d[[0, 71]] > 2.0).all(), alone.d[[0, 71]]  # the level beams: over it
    av.sensed(scan, 0.1, level)
    ahead = av.bins.d[[0, 71]]
    assert ahead == pytest.approx(0.9, abs=0.05), ahead
    over = RefR(np.array([2.0, 0.0, 1.8]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))
    out = av.limit(over, level, 0.1, 0.002)
    assert out.xi[0] - 0.6 <= 0.9 - R_DRONE - cfg.distance_m + 1e-9, out.xi
    # a second later the memory has let it go: the level scan alone (free over the top)
    later = _scan(BOX_BELOW, level, tmp_path, SCAN2D_NO_LOW_RING)
    av.sensed(later, 1.2, level)
    assert (av.bins.d[[0, 71]] > 2.0).all(), av.bins.d[[0, 71]]


def test_the_down_cones_low_ring_sees_a_face_below_the_level_scan(tmp_path: Path) -> None:
    """The same drone level at 1.8 m, 0.9 m from the face of the box whose top is at
    1.6 m: the level scan passes over it, and scan2d's 70° ring (20° below the
    horizontal) meets the face ~0.33 m below, in the band: its sector ahead is bounded
    by one scan, with no memory (its neighbour, between the ring's 45° azimuths, not)."""
    level = make_state((0.6, 0.0, 1.8))
    bins = ObstacleBins(72, 0.5, False, (ROOM_LO[2], ROOM_HI[2]))
    bins.update(_scan(BOX_BELOW, level, tmp_path), 0.0, level[:3])
    assert bins.d[0] == pytest.approx(0.9, abs=0.02), bins.d[0]
    assert bins.d[71] > 2.0, bins.d[71]
    without = ObstacleBins(72, 0.5, False, (ROOM_LO[2], ROOM_HI[2]))
    without.update(_scan(BOX_BELOW, level, tmp_path, SCAN2D_NO_LOW_RING), 0.0, level[:3])
    assert without.d[0] > 2.0, without.d[0]


#: a low box whose edge (x = 0.15 m) lies under the 0.26 m sphere of a drone at x = 0,
#: beside its straight-down ray
EDGE_BOX = """name = "edge"
[[obstacle]]
kind = "box"
center = [0.75, 0.0, 0.4]
size = [1.2, 1.2, 0.8]
"""


def _descend(spec_rangers: tuple | None, tmp_path: Path) -> tuple[float, float]:
    """A drone at x = 0 descending from 2.2 m at 0.5 m/s beside EDGE_BOX (the reference
    0.3 m below it), scanned every 0.1 s with scan2d (its rangers replaced by
    ``spec_rangers`` if given) and limited by the avoidance; a kinematic drone follows
    the limited reference's height. (lowest centre height, least gap sphere to box)."""
    from dataclasses import replace

    f = tmp_path / "edge.toml"
    f.write_text(EDGE_BOX)
    world = World.load(f, ROOM_LO, ROOM_HI)
    spec = PRESETS["scan2d"] if spec_rangers is None else replace(PRESETS["scan2d"],
                                                                  rangers=spec_rangers)
    sensor = RangeSensor(spec, world, seed=0)
    av = Avoidance(AvoidanceConfig(enabled="on"), R_DRONE, ROOM_LO, ROOM_HI)
    x = make_state((0.0, 0.0, 2.2))
    lowest, gap = math.inf, math.inf
    for k in range(400):                      # 4 s at 10 ms
        t = 0.01 * k
        if k % 10 == 0:
            av.sensed(sensor.scan(x, t), t, x)
        ref = RefR(np.array([0.0, 0.0, x[2] - 0.3]), np.array([0.0, 0.0, -0.5]),
                   np.array([1.0, 0, 0, 0]))
        out = av.limit(ref, x, t, 0.01)
        vz = float(np.clip(out.xi_dot[2], -0.5, 0.0)) if out.xi[2] < x[2] else 0.0
        x[2] += vz * 0.01
        x[5] = vz
        lowest = min(lowest, float(x[2]))
        gap = min(gap, math.hypot(0.15, max(x[2] - 0.8, 0.0)) - R_DRONE)
        if gap < 0.0:                         # the sphere meets the edge
            break
    return lowest, gap


def test_the_down_cone_bounds_the_descent_onto_an_edge_beside_the_down_ray(
        tmp_path: Path) -> None:
    """The box's top edge lies 0.15 m from the drone's vertical, under its 0.26 m sphere:
    straight down, the ranger sees the floor (the room's, no bound). scan2d's down cone
    sees the top within radius + distance of the vertical and more than 45° below: the
    descent stops at the safety distance above it (gap ≈ distance_m). With the single
    down ray of before (the rangers up and down only) the same descent meets the edge."""
    lowest, gap = _descend(None, tmp_path)
    print(f"\ncone: lowest {lowest:.3f} m, least gap {gap:.3f} m")
    assert gap > 0.4 and lowest > 0.8 + 0.7, (lowest, gap)
    one_ray = ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))
    lowest, gap = _descend(one_ray, tmp_path)
    print(f"one down ray: lowest {lowest:.3f} m, least gap {gap:.3f} m")
    assert gap < 0.0, (lowest, gap)


def _beams(pos: tuple[float, float, float], rows: list[tuple[float, float]]) -> Scan:
    """A scan by hand from ``pos``: one beam per (angle below the horizontal in °, range),
    all toward +x (sector 0)."""
    d = np.array([[math.cos(math.radians(a)), 0.0, -math.sin(math.radians(a))]
                  for a, _ in rows])
    n = len(rows)
    return Scan(0, np.zeros(n), np.tile(pos, (n, 1)), d, d.copy(),
                np.array([r for _, r in rows]))


def test_floor_returns_and_steep_ones_do_not_bound_their_sector_they_prove_it_free(
        ) -> None:
    """At 0.4 m, toward +x: a level beam meets a wall 4 m out; a beam 35° down meets the
    floor 0.57 m out, within the band; one 55° down meets an obstacle's top 0.3 m below,
    0.21 m out (more than 45° below: the vertical's). Neither of the two is an obstacle
    of the sector: they prove it free up to them, and the level beam's 4 m stands
    (counted as obstacles, the down cone's eight returns 45° apart on the floor or on a
    top within the band held the drone where it was). Without the room (floor, ceiling
    unknown) the floor return bounds it."""
    z = 0.4
    scan = _beams((0.0, 0.0, z), [(0.0, 4.0), (35.0, z / math.sin(math.radians(35.0))),
                                   (55.0, 0.3 / math.sin(math.radians(55.0)))])
    room = ObstacleBins(72, 0.5, False, (ROOM_LO[2], ROOM_HI[2]))
    room.update(scan, 0.0, np.array([0.0, 0.0, z]))
    assert room.d[0] == pytest.approx(4.0, abs=0.01)     # along the sector's centre, 2.5° off
    no_room = ObstacleBins(72, 0.5)
    no_room.update(scan, 0.0, np.array([0.0, 0.0, z]))
    assert no_room.d[0] == pytest.approx(z / math.tan(math.radians(35.0)), abs=0.01)
    steep_only = _beams((0.0, 0.0, z), [(0.0, 4.0), (55.0, 0.3 / math.sin(math.radians(55.0)))])
    no_room.update(steep_only, 0.0, np.array([0.0, 0.0, z]))
    assert no_room.d[0] == pytest.approx(4.0, abs=0.01)


def numpy_fold(scan: Scan, position: np.ndarray, n: int, band_m: float, go_no_data: bool,
               u: np.ndarray, room_z: tuple[float, float] = (-math.inf, math.inf)
               ) -> np.ndarray:
    """The scan's fold of ObstacleBins.update stated in numpy, beam arrays at once (the
    compiled slave.avoidance.fold_scan is checked against it): per sector the nearest
    return in the band within the farthest any beam proved free, NaN without data; a
    return on the room's floor or ceiling (``room_z``, within ROOM_TOLERANCE_M), or more
    than 45° below or above the drone, is none, its beam free up to it; a beam without a
    return proves no more than its range limit."""
    r = scan.ranges_m
    dirs = scan.directions_r
    o = scan.origins_r
    b = band_m
    horiz = np.hypot(dirs[:, 0], dirs[:, 1])
    ok = (horiz > 0.5) & ~np.isnan(r)  # beams within 60° of the horizontal
    hit = ok & np.isfinite(r)
    z = o[:, 2] + np.where(hit, r, 0.0) * dirs[:, 2]
    room = hit & ~((z > room_z[0] + ROOM_TOLERANCE_M) & (z < room_z[1] - ROOM_TOLERANCE_M))
    rel_hit = o[:, :2] + np.where(hit, r, 0.0)[:, None] * dirs[:, :2] - position[:2]
    steep = np.abs(z - position[2]) > np.hypot(rel_hit[:, 0], rel_hit[:, 1])
    near = hit & ~room & (np.abs(z - position[2]) <= b)
    in_band = near & ~steep            # more than 45° below or above: the vertical's
    own = room | (near & steep)
    # the others prove their sector free up to where they leave the band, when they
    # start in it: s_out along the ray (inf: a level beam never leaves it), or up to the
    # floor (ceiling) if they meet it first
    h0 = o[:, 2] - position[2]
    dz = dirs[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_out = np.where(dz > 0, (b - h0) / dz, np.where(dz < 0, (-b - h0) / dz, np.inf))
    s_out = np.where(own, np.minimum(s_out, np.where(own, r, np.inf)), s_out)
    lim = np.full(len(r), np.inf) if scan.limits_m is None else scan.limits_m
    s_out = np.where(~hit & ok, np.minimum(s_out, lim), s_out)  # nothing seen: to its limit
    carved = ok & ~in_band & (np.abs(h0) <= b)
    ok = in_band | carved
    s = np.where(in_band, r, np.where(carved & np.isfinite(s_out), s_out, 0.0))
    az = np.arctan2(dirs[:, 1], dirs[:, 0]) % (2 * math.pi)
    k = np.minimum((az * n / (2 * math.pi)).astype(int), n - 1)
    # a return's (or a band exit's) horizontal distance from the drone's position now
    pts = o[:, :2] + (s * horiz)[:, None] * (dirs[:, :2] / np.maximum(horiz, 1e-9)[:, None])
    rel = pts - position[:2]
    bounded = in_band | (carved & np.isfinite(s_out) & (not go_no_data))
    dist = np.where(bounded, np.einsum("ij,ij->i", rel, u[k]), np.inf)
    # per sector: the nearest return in the band, within the farthest any beam
    # proved free (a steep beam leaving the band early does not hide a level one's)
    d = np.full(n, np.nan)
    for kk in np.unique(k[ok]):
        sel = ok & (k == kk)
        d[kk] = min(float(np.min(dist[sel & in_band], initial=np.inf)),
                    float(np.max(dist[sel])))
    return d


def test_the_compiled_fold_is_the_numpy_statement_on_real_scans() -> None:
    """Scanner and lidar scans in the pillars world, level and tilted (the band exits),
    with and without go_no_data, with and without the room's floor and ceiling (low, the
    floor's returns lie in the band): the same sectors to the last bit (a yaw of 0.3°: no
    beam on a sector's edge, where numpy's arctan2 and libm's may differ by an ulp)."""
    world = World.load(Path(__file__).resolve().parents[2] / "configs" / "worlds" /
                       "pillars.toml", ROOM_LO, ROOM_HI)
    cy, sy = math.cos(math.radians(0.15)), math.sin(math.radians(0.15))
    for preset in ("scan2d", "lidar16"):
        sensor = RangeSensor(PRESETS[preset], world, seed=1)
        for pos, tilt in (((1.5, 0.5, 1.0), 0.0), ((0.3, -1.6, 1.4), 0.2),
                          ((2.9, 2.5, 0.6), -0.3), ((3.5, 0.2, 2.7), 0.1),
                          ((-1.0, -2.5, 0.35), 0.5)):
            x = make_state(pos)
            c, s = math.cos(tilt / 2), math.sin(tilt / 2)
            x[6:10] = [cy * c, cy * s, sy * s, sy * c]   # q_yaw ⊗ q_roll
            scan = sensor.scan(x)
            p = np.add(pos, [0.05, -0.02, 0.03])
            for go, room_z in ((False, (-math.inf, math.inf)), (True, (-math.inf, math.inf)),
                               (False, (ROOM_LO[2], ROOM_HI[2]))):
                bins = ObstacleBins(72, 0.5, go, room_z)
                bins.update(scan, 0.0, p)
                want = numpy_fold(scan, p, 72, 0.5, go, bins.u, room_z)
                np.testing.assert_array_equal(bins.d, want, err_msg=f"{preset} {pos}")
                assert np.isfinite(want).sum() > 5, (preset, pos)


def random_limit_case(rng: np.random.Generator, spread_m: float, speed_sd_m_s: float,
                      d_min_m: float) -> tuple[np.ndarray, RefR, np.ndarray]:
    """A random drone (within ``spread_m`` of the origin, its velocity of deviation
    ``speed_sd_m_s``), reference (1.5 m and 2 m/s of deviation from it) and 72 sector
    distances (``d_min_m`` to 4 m), for the limit's property tests."""
    x = make_state(rng.uniform(-spread_m, spread_m, 3))
    x[3:6] = rng.normal(0, speed_sd_m_s, 3)
    d = rng.uniform(d_min_m, 4.0, 72)
    ref = RefR(x[:3] + rng.normal(0, 1.5, 3), rng.normal(0, 2, 3), np.array([1.0, 0, 0, 0]))
    return x, ref, d


def test_a_point_ahead_and_below_the_band_bounds_the_horizontal_reference_only() -> None:
    """A return 0.7 m below the drone and 0.9 m ahead: more than ``band_m`` below (no
    sector counts it) and outside the vertical's cone (nor does the vertical), 1.14 m
    away, 0.38 m beyond the safety distance. A reference diving at it (1.5 m ahead and
    0.6 m down, 2 m/s and 0.9 m/s) keeps its vertical lead and speed, the vertical's and
    the box's to bound, and loses what its 3D lead and speed toward the point exceed,
    horizontally (straight down, the drone never meets the point). Without the
    point, nothing bounds it. Braking at the box's ceiling
    with the same point below, the reference's lead down stays (a 3D cut lifted it and
    the drone hit the ceiling)."""
    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    free = np.full(72, np.inf)
    x = make_state((0.0, 0.0, 2.0))
    x[3], x[5] = 2.0, -0.9
    point = np.array([[0.9, 0.0, 1.3]])
    ref = RefR(np.array([1.5, 0.0, 1.4]), np.array([2.0, 0.0, -0.9]), np.array([1.0, 0, 0, 0]))
    assert limit_reference(ref, x, free, u, cfg, R_DRONE) == (ref, False)
    out, changed = limit_reference(ref, x, free, u, cfg, R_DRONE, holes=point)
    assert changed
    assert out.xi[2] == ref.xi[2] and out.xi_dot[2] == ref.xi_dot[2]   # the vertical's
    q = point[0] - x[0:3]
    m = q / np.linalg.norm(q)
    g = float(np.linalg.norm(q)) - R_DRONE - cfg.distance_m
    lead_ok = max(g - max(float(m @ x[3:6]), 0.0) * cfg.delay_s, 0.0)
    speed_ok = float(approach_speed(np.array(g), cfg.brake_accel_m_s2, cfg.reaction_s))
    m_h, m_z = math.hypot(m[0], m[1]), m[2]
    # the horizontal parts, the vertical's given (here the dive's lead down alone takes
    # all of the 3D lead: none is left ahead)
    assert out.xi[0] - x[0] <= max(lead_ok - m_z * (ref.xi[2] - x[2]), 0.0) / m_h + 1e-9
    assert out.xi_dot[0] <= max(speed_ok - m_z * ref.xi_dot[2], 0.0) / m_h + 1e-9
    assert out.xi[0] < 0.2 and out.xi_dot[0] < 0.6          # held off, horizontally
    assert out.xi[1] == 0.0 and out.xi_dot[1] == 0.0        # nothing sideways
    # climbing at the box's ceiling, its reference braking down: the lead down is kept
    x = make_state((0.0, 0.0, 2.55))
    x[3], x[5] = 1.0, 0.6
    brake = RefR(np.array([0.8, 0.0, 2.2]), np.array([1.0, 0.0, -0.3]), ref.q_psi)
    out, changed = limit_reference(brake, x, free, u, cfg, R_DRONE, box_z=(0.3, 2.5),
                                   holes=np.array([[0.9, 0.0, 1.85]]))
    assert changed and out.xi[2] == brake.xi[2] and out.xi_dot[2] == brake.xi_dot[2]
    assert out.xi[0] < brake.xi[0]


def test_every_point_and_sector_bound_holds_and_the_vertical_is_left_alone() -> None:
    """1,000 random drones, references, sectors and remembered points that no sector and
    no vertical gap counts (slave.avoidance.hole_points): after the limit, the lead and
    the speed along every point's horizontal direction and every sector's are within
    their bounds (slave.avoidance.hole_bounds), and the points never change the vertical
    that the vertical's and the box's bounds left."""
    from slave.avoidance import hole_bounds, hole_points

    cfg = AvoidanceConfig(enabled="on")
    u = ObstacleBins(72, 0.5).u
    rng = np.random.default_rng(11)
    reach = R_DRONE + cfg.distance_m
    bounded = 0
    for _ in range(1000):
        x, ref, d = random_limit_case(rng, 1.0, 1.0, 0.5)
        pts = hole_points(x[:3] + rng.normal(0, 1.2, (40, 3)), x[:3], cfg.band_m, reach)
        up_down = (rng.choice([math.inf, rng.uniform(0.3, 2.5)]),
                   rng.choice([math.inf, rng.uniform(0.3, 2.5)]))
        plain, _ = limit_reference(ref, x, d, u, cfg, R_DRONE, up_down, (-1.5, 1.5))
        out, _ = limit_reference(ref, x, d, u, cfg, R_DRONE, up_down, (-1.5, 1.5), pts)
        assert out.xi[2] == plain.xi[2] and out.xi_dot[2] == plain.xi_dot[2]
        if not len(pts):
            continue
        h, lead_h, speed_h = hole_bounds(pts, x, float(out.xi[2] - x[2]),
                                         float(out.xi_dot[2]), cfg, R_DRONE)
        gap = d - R_DRONE - cfg.distance_m
        lead_s = np.maximum(gap - np.maximum(u @ x[3:5], 0.0) * cfg.delay_s, 0.0)
        speed_s = approach_speed(gap, cfg.brake_accel_m_s2, cfg.reaction_s)
        lead, vel = out.xi[0:2] - x[0:2], out.xi_dot[0:2]
        assert np.all(h @ lead <= lead_h + 1e-9) and np.all(u @ lead <= lead_s + 1e-9)
        assert np.all(h @ vel <= speed_h + 1e-9) and np.all(u @ vel <= speed_s + 1e-9)
        bounded += bool(np.any(out.xi[0:2] != plain.xi[0:2]))
    assert bounded > 40, bounded
