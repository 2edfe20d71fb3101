"""Master-side avoidance (common/control/obstacle_avoidance.py, docs/world.md): the virtual
drone stops at the safety distance from a known obstacle with a braking curve, slides
along a wall, backs away unhindered, and the governor stays continuous in the sticks and
the state with obstacle points near."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError, ConfigFile
from common.control.envelope_governor import (
    F_OBSTACLE,
    G_AUTH,
    G_G,
    G_OB_SLIDE,
    Z_A_F,
    govern,
)
from common.control.obstacle_avoidance import (
    ObstacleAvoidance,
    ObstacleAvoidanceConfig,
    bin_points,
    box_surface_points,
    inside_room,
)
from common.control.virtual_pid import Sticks
from common.control.workspace import Box
from common.maths.frames import vector_r_to_v, vector_v_to_r
from common.sim.virtual_kernels import govern as compiled_govern
from master.build import build_drone
from master.virtual_drone import VirtualDrone
from tests.support.continuity import assert_continuous

CF = ConfigFile.load("configs/default.toml")
DT = 1e-3
RADIUS = 0.26
D_SAFE = 0.5
R = RADIUS + D_SAFE


def pillar_r(x_v: float, z_v: float, radius_m: float = 0.15, cell_m: float = 0.1
             ) -> np.ndarray:
    """A floor-to-ceiling pillar at (x_v, z_v) as map cells would hold it, in R."""
    n = max(8, math.ceil(2 * math.pi * radius_m / cell_m))
    a = np.arange(n) * 2 * math.pi / n
    ys = np.arange(0.05, 3.0, cell_m)
    ring = np.stack([x_v + radius_m * np.cos(a), z_v + radius_m * np.sin(a)], axis=1)
    pts_v = np.array([(x, y, z) for x, z in ring for y in ys])
    return vector_v_to_r(pts_v)


def wall_r(z_v: float, cell_m: float = 0.1) -> np.ndarray:
    """A wall z_v = const across the room (x_v in [−3.5, 3.5]), in R."""
    xs, ys = np.arange(-3.5, 3.5, cell_m), np.arange(0.05, 3.0, cell_m)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts_v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z_v)], axis=1)
    return vector_v_to_r(pts_v)


def drone_with(points_r: np.ndarray | None, at: tuple[float, float, float],
               cf: ConfigFile = CF) -> VirtualDrone:
    d = build_drone(cf)
    assert d.avoidance is not None
    if points_r is not None:
        pts = np.array(points_r)
        d.avoidance.set_source(lambda: pts)
    d.reset(at)
    d.armed = True
    return d


def sticks_toward(phi: float, s: float) -> Sticks:
    """Roll and pitch that push the drone (yaw 0) along (cos φ, sin φ) in (x_v, z_v)."""
    return Sticks(s * math.sin(phi), -s * math.cos(phi), 0.0, 0.0)


def surface_distance(d: VirtualDrone, pts_v: np.ndarray) -> float:
    return float(np.linalg.norm(pts_v - d.position, axis=1).min()) - RADIUS


# -- the braking curve stops the drone at the safety distance ---------------------------
def plane_r(phi: float, distance_m: float, half_width_m: float = 3.0, cell_m: float = 0.1
            ) -> np.ndarray:
    """A wall across the direction (cos φ, sin φ) of (x_v, z_v), ``distance_m`` from the
    origin, ``2 half_width_m`` wide, floor to ceiling, in R."""
    n = np.array([math.cos(phi), math.sin(phi)])
    t = np.array([-n[1], n[0]])
    w = np.arange(-half_width_m, half_width_m, cell_m)
    ys = np.arange(0.05, 3.0, cell_m)
    W, Y = np.meshgrid(w, ys, indexing="ij")
    xz = distance_m * n + W.ravel()[:, None] * t
    return vector_v_to_r(np.stack([xz[:, 0], Y.ravel(), xz[:, 1]], axis=1))


# ~2 s an example (a compiled governor stepping a wall of 0.1 m cells): make test runs it
# in its idle lane; test-fast keeps the pillar's stop below
@pytest.mark.slow
@pytest.mark.untimed
@settings(max_examples=5, deadline=None, derandomize=True)
@given(phi=st.floats(0.0, 2 * math.pi), s=st.floats(0.3, 1.0), start_m=st.floats(1.0, 3.0))
def test_a_stick_held_toward_a_wall_stops_the_drone_at_the_safety_distance(
        phi: float, s: float, start_m: float) -> None:
    """Any direction, stick and run-up: the drone brakes along the curve and comes to
    rest at the safety distance from a wall of map cells across its way (the parts of
    the wall outside the room left out)."""
    pts_r = plane_r(phi, start_m)
    d = drone_with(pts_r, (0.0, 1.5, 0.0))
    assert d.avoidance is not None
    d.avoidance.refresh(0.0, d.position, force=True)
    pts_v = d.avoidance.points_v
    u = sticks_toward(phi, s)
    dmin = math.inf
    for _ in range(5000):
        d.step(u, DT)
        dmin = min(dmin, surface_distance(d, pts_v))
    final = surface_distance(d, pts_v)
    assert dmin >= D_SAFE - 0.03, f"within {dmin:.3f} m of the wall"
    if start_m - R - 0.05 > 0.3:  # room to get going: it parks at the distance
        assert final <= D_SAFE + 0.15, f"stopped {final:.3f} m away: braked too early"
    assert d.avoidance.time_at_limit_s > 0.5


def test_a_stick_aimed_at_a_pillar_stops_the_drone_at_the_safety_distance() -> None:
    pts_r = pillar_r(2.0, 0.0)
    pts_v = vector_r_to_v(pts_r)
    d = drone_with(pts_r, (0.0, 1.5, 0.0))
    dmin = fly(d, sticks_toward(0.0, 1.0), 4000, pts_v)
    assert dmin == pytest.approx(D_SAFE, abs=0.03)
    assert surface_distance(d, pts_v) == pytest.approx(D_SAFE, abs=0.03)
    assert np.hypot(d.x[3], d.x[5]) < 0.05


def test_without_the_avoidance_the_same_stick_hits_the_pillar() -> None:
    """The test above can fail: with ``[master_avoidance] enabled = "off"`` the drone
    flies into the pillar."""
    pts_v = vector_r_to_v(pillar_r(2.0, 0.0))
    d = build_drone(CF.with_overrides(['master_avoidance.enabled="off"']))
    assert d.avoidance is None
    d.reset((0.0, 1.5, 0.0))
    d.armed = True
    dmin = math.inf
    for _ in range(3000):
        d.step(sticks_toward(0.0, 1.0), DT)
        dmin = min(dmin, surface_distance(d, pts_v))
    assert dmin < 0.0


# -- sliding, backing away ---------------------------------------------------------------
def fly(d: VirtualDrone, u: Sticks, steps: int, pts_v: np.ndarray | None = None
        ) -> float:
    dmin = math.inf
    for _ in range(steps):
        d.step(u, DT)
        if pts_v is not None:
            dmin = min(dmin, surface_distance(d, pts_v))
    return dmin


def test_sliding_along_a_wall_keeps_the_tangential_speed() -> None:
    """At the safety distance from a wall (z_v = 1.5), a stick pushing into the wall and
    along it: the drone stays at the distance and moves along the wall as fast as the
    along-wall part of the stick alone makes it in the open."""
    wall = wall_r(1.5)
    pts_v = vector_r_to_v(wall)
    start = (3.0, 1.5, 1.5 - R - 0.05)
    d = drone_with(wall, start)
    dmin = fly(d, Sticks(0.5, 0.5, 0.0, 0.0), 1500, pts_v)   # into (+z) and along (−x)
    free = drone_with(None, start)
    fly(free, Sticks(0.0, 0.5, 0.0, 0.0), 1500)                # along only, no wall
    assert dmin >= D_SAFE - 0.02
    v_along, v_free = -d.x[3], -free.x[3]
    assert v_free > 1.0
    # measured 0.73: the wall's cells beside its normal still brake a little at the
    # exact distance (docs/world.md); without the centripetal term of the bound, 0.2
    assert v_along >= 0.65 * v_free, (v_along, v_free)
    assert d.x[5] < 0.05                                       # no speed into the wall


@pytest.mark.parametrize("thrust", [-0.6, 0.6], ids=["down", "up"])
def test_a_drone_just_inside_the_safety_distance_of_a_wall_still_climbs_and_descends(
        thrust: float) -> None:
    """2 cm nearer a wall than the safety distance (a landing beside a wall): the thrust
    stick moves it along the wall, down or up, as in the open, and no nearer. (Shown
    failing with the barrier of every cell moved in to the current distance: the cells
    5 cm above and below, then at the distance, forbade both.)"""
    wall = wall_r(1.5)
    start = (3.0, 1.5, 1.5 - R + 0.02)
    d, free = drone_with(wall, start), drone_with(None, start)
    dmin = fly(d, Sticks(0.0, 0.0, 0.0, thrust), 1000, vector_r_to_v(wall))
    fly(free, Sticks(0.0, 0.0, 0.0, thrust), 1000)
    moved, moved_free = d.position[1] - start[1], free.position[1] - start[1]
    assert abs(moved_free) > 0.4
    assert moved == pytest.approx(moved_free, rel=0.25), (moved, moved_free)
    assert dmin >= D_SAFE - 0.02 - 0.01


def test_along_a_wall_only_the_sticks_pass_unchanged() -> None:
    wall = wall_r(1.5)
    start = (3.0, 1.5, 1.5 - R - 0.02)
    d, free = drone_with(wall, start), drone_with(None, start)
    fly(d, Sticks(0.0, 0.6, 0.0, 0.0), 1200)
    fly(free, Sticks(0.0, 0.6, 0.0, 0.0), 1200)
    assert d.x[3] == pytest.approx(free.x[3], rel=0.1)       # measured 0.93
    # the cells beside the wall's normal push it off a little (measured −0.53 m/s after
    # 1.2 s from 0.02 m beyond the distance), never into the wall
    assert d.x[5] <= 0.02


def shelf_corner() -> tuple[np.ndarray, tuple[float, float, float]]:
    """``warehouse``'s long shelf (R: x in [−3.45, −2.95], y in [−2.5, 2.5], 2 m high) as
    0.1 m cells, in R, and a start in V where a live landing once hovered: 0.19 m above
    its top, 0.738 m beyond its end (its edge 0.762 m away, R = 0.76 m), at the box's
    margin (0.5 m from the room's wall)."""
    box = Box(np.array([-3.45, -2.5, 0.0]), np.array([-2.95, 2.5, 2.0]))
    start = vector_r_to_v(np.array([[-3.5, -3.238, 2.19]]))[0]
    return box_surface_points(box, 0.1), (float(start[0]), float(start[1]), float(start[2]))


def shelf_edge() -> tuple[np.ndarray, tuple[float, float, float]]:
    """A shelf 1 m high in the open (V: x in [1, 2], z in [−1.5, 1.5]) as 0.1 m cells, in
    R, and a start 0.19 m above its top and 0.738 m from its side, in V."""
    box = Box(np.array([1.0, 0.0, -1.5]), np.array([2.0, 1.0, 1.5]))
    return vector_v_to_r(box_surface_points(box, 0.1)), (1.0 - 0.738, 1.19, 0.0)


def landing_beside(shelf: tuple[np.ndarray, tuple[float, float, float]], slide_gain: float,
                   thrust: float) -> tuple[float | None, float, VirtualDrone]:
    """The landing's last phase (the stick pressed down, nothing else) from the shelf's
    start: (when it touched the floor or None in 12 s, its nearest distance, the drone)."""
    pts_r, start = shelf
    pts_v = vector_r_to_v(pts_r)
    d = drone_with(pts_r, start,
                   CF.with_overrides([f"master_avoidance.slide_gain={slide_gain}"]))
    dmin, landed_s = math.inf, None
    for i in range(12000):
        d.step(Sticks(0.0, 0.0, 0.0, thrust), DT)
        dmin = min(dmin, surface_distance(d, pts_v))
        if d.position[1] < 0.02:
            landed_s = i * DT
            break
    return landed_s, dmin, d


@pytest.mark.parametrize("shelf", [shelf_edge, shelf_corner], ids=["edge", "corner"])
@pytest.mark.parametrize("thrust", [-0.25, -0.6])
def test_a_landing_above_a_shelfs_edge_slides_off_it_and_lands(shelf: object,
                                                              thrust: float) -> None:
    """A live landing once hovered 38 s above a shelf's edge (docs/world.md): the edge
    floors the descent, and the pressed-down stick has nothing horizontal. Its blocked
    part now slides the drone off the edge (the governor's step 4c): it lands within 4 s
    (measured ~2-3 s), never nearer than the safety distance.
    Shown failing with ``slide_gain = 0`` (the next test)."""
    assert callable(shelf)
    landed_s, dmin, d = landing_beside(shelf(), 1.0, thrust)
    assert landed_s is not None and landed_s <= 4.0, (landed_s, d.position)
    assert dmin >= D_SAFE - 0.03, f"within {dmin:.3f} m of the shelf"


@pytest.mark.parametrize("shelf", [shelf_edge, shelf_corner], ids=["edge", "corner"])
def test_without_the_slide_the_landing_creeps_down_beside_the_edge(shelf: object) -> None:
    """``slide_gain = 0``: only the penetration's push moves the drone off the edge, a
    few mm/s; it takes more than 5 s to land (measured 8 and 11 s here; live, where the
    map's cells are not a box's faces, it had not landed after 38 s)."""
    assert callable(shelf)
    landed_s, dmin, _ = landing_beside(shelf(), 0.0, -0.25)
    assert landed_s is None or landed_s > 5.0, landed_s
    assert dmin >= D_SAFE - 0.03


def state(p: tuple[float, float, float], v: tuple[float, float, float]) -> list[float]:
    return [*p, *v, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def params_and_points(pts_r: np.ndarray) -> tuple[tuple[float, ...], np.ndarray, VirtualDrone]:
    d = drone_with(pts_r, (0.0, 1.5, 0.0))
    assert d.governor is not None and d.avoidance is not None
    d.avoidance.refresh(0.0, d.position, force=True)
    return d.governor.params, d.avoidance.bins_v, d


def test_backing_away_is_never_limited() -> None:
    """Near a pillar (at or beyond the safety distance), at rest or moving away, a
    stick away from it gives the same floats as with no obstacle at all."""
    G, _, d = params_and_points(pillar_r(1.0, 0.0))
    assert d.avoidance is not None
    rng = np.random.default_rng(3)
    for _ in range(400):
        gap = rng.uniform(0.0, 1.0)
        phi = rng.uniform(-1.2, 1.2)               # the pillar is at +x: away is −x
        p = (1.0 - (R + 0.15 + gap) * math.cos(phi), 1.5, -(R + 0.15 + gap) * math.sin(phi))
        away = (-math.cos(phi), -math.sin(phi))
        speed = rng.uniform(0.0, 2.5)
        x = state(p, (speed * away[0], 0.0, speed * away[1]))
        d.avoidance.refresh(0.0, p, force=True)
        q = d.avoidance.bins_v
        s = rng.uniform(0.2, 1.0)
        u = sticks_toward(math.atan2(away[1], away[0]), s)
        with_q = govern(G, u.roll, u.pitch, u.yaw, u.thrust, x, [0.0] * 5, DT, q)
        without = govern(G, u.roll, u.pitch, u.yaw, u.thrust, x, [0.0] * 5, DT)
        assert with_q == without
        assert not with_q[4] & F_OBSTACLE


def test_toward_the_pillar_the_same_stick_is_cut() -> None:
    G, q, _ = params_and_points(pillar_r(1.0, 0.0))
    x = state((0.0, 1.5, 0.0), (1.5, 0.0, 0.0))
    u = sticks_toward(0.0, 1.0)
    out = govern(G, u.roll, u.pitch, u.yaw, u.thrust, x, [0.0] * 5, DT, q)
    assert out[4] & F_OBSTACLE


# -- continuity ------------------------------------------------------------------------
def _outputs(G: tuple[float, ...], u: Sticks, x: list[float], q: np.ndarray) -> np.ndarray:
    """:func:`govern` (compiled when numba is there: the same function, ~100× faster with
    74 points to loop over)."""
    phi, theta, w, T, _ = compiled_govern(np.array(G), u.roll, u.pitch, u.yaw, u.thrust,
                                          np.array(x), np.zeros(5), DT, q)
    return np.array([phi, theta, w, T])


@pytest.mark.slow
@pytest.mark.untimed  # seconds of CPU, no timing: make test's idle lane, not test-fast
def test_the_output_is_continuous_in_the_sticks_and_the_state_near_obstacles() -> None:
    """Sweeps of each stick and of the position and velocity across the onset of the
    obstacles' bound (a pillar, a wall): no step between neighbouring inputs."""
    for pts in (pillar_r(1.0, 0.0), wall_r(1.0)):
        G, q, _ = params_and_points(pts)
        cases = [state((0.0, 1.5, 0.0), (1.2, 0.0, 0.3)),
                 state((-0.2, 1.5, 0.1), (0.4, 0.1, 0.9)),
                 state((0.1, 1.2, -0.1), (2.0, -0.2, 1.5))]
        for x in cases:
            # state 0.03: near the thrust limit the horizontal share sqrt(T² − f²) is
            # steep (the governor's own; 0.023 measured here)
            assert_continuous(lambda u, xx, G=G, q=q: _outputs(G, u, xx, q), x,
                              base_sticks=(0.7, -0.6, 0.2, 0.3), stick_points=2001,
                              stick_tol=0.02, state_sticks=Sticks(0.7, -1.0, 0.5, 0.3),
                              state_tol=0.03)
    # above a shelf's edge, the thrust stick held down (the jerk-limited demand there
    # already): the slide (step 4c) acts
    pts_r, _ = shelf_edge()
    G, _, _ = params_and_points(pts_r)
    q = bin_points(vector_r_to_v(pts_r), np.array((1.0 - 0.675, 1.35, 0.0)), 72, 4.0)
    a_held = G[G_G] * G[G_AUTH] * -0.6

    def held(u: Sticks, xx: list[float], G: tuple[float, ...] = G) -> np.ndarray:
        z = np.zeros(5)
        z[Z_A_F] = a_held
        phi, theta, w, T, _ = compiled_govern(np.array(G), u.roll, u.pitch, u.yaw,
                                              u.thrust, np.array(xx), z, DT, q)
        return np.array([phi, theta, w, T])

    # 0.35 m above the top, the edge at 0.761 m: the sweeps stay above the top's level
    # (crossing it inside the safety distance, the vertical floor of a point level with
    # the drone jumps from 0 to none, with or without the slide: docs/world.md)
    start = (1.0 - 0.675, 1.35, 0.0)
    no_slide = list(G)
    no_slide[G_OB_SLIDE] = 0.0
    down, x = Sticks(0.0, 0.0, 0.0, -0.6), state(start, (0.0, 0.0, 0.0))
    assert held(down, x)[1] > held(down, x, tuple(no_slide))[1] + 0.03  # it slides off
    for v in ((0.0, 0.0, 0.0), (0.1, -0.3, 0.05)):
        x = state(start, v)
        assert_continuous(held, x, base_sticks=(0.2, -0.1, 0.0, -0.6), stick_points=2001,
                          stick_tol=0.02, state_sticks=Sticks(0.2, -0.1, 0.0, -0.6),
                          state_tol=0.03)


# -- the pieces ------------------------------------------------------------------------
def test_each_bin_keeps_its_nearest_point_up_and_down_included() -> None:
    rng = np.random.default_rng(1)
    P = rng.uniform(-3, 3, (2000, 3))
    p = np.array([0.1, 0.2, -0.3])
    q = bin_points(P, p, 72, 2.5)
    d = P - p
    r = np.linalg.norm(d, axis=1)
    horiz = np.hypot(d[:, 0], d[:, 2])
    k = np.minimum((np.arctan2(d[:, 2], d[:, 0]) % (2 * math.pi) * 72 / (2 * math.pi))
                   .astype(int), 71)
    k = np.where(d[:, 1] > horiz, 72, np.where(-d[:, 1] > horiz, 73, k))
    want = {int(b): P[np.argmin(np.where((k == b) & (r <= 2.5), r, np.inf))]
            for b in np.unique(k[r <= 2.5])}
    assert len(q) == len(want)
    got = {tuple(row) for row in q}
    assert got == {tuple(v) for v in want.values()}


def test_points_on_the_boxs_faces_are_left_to_the_box() -> None:
    d = build_drone(CF)
    pts = np.array([[0.0, 0.02, 0.0], [0.0, 1.5, 3.95], [1.0, 1.0, 1.0]])
    assert inside_room(pts, d.workspace, 0.15).tolist() == [[1.0, 1.0, 1.0]]


def test_workspace_obstacles_are_braked_for_without_a_map() -> None:
    box = Box(np.array([1.0, 0.0, -0.5]), np.array([1.5, 3.0, 0.5]))
    pts = box_surface_points(box, 0.1)
    assert len(pts) > 100 and np.all((pts >= box.lo - 1e-12) & (pts <= box.hi + 1e-12))
    cf = CF.with_overrides(['workspace.obstacles=[{lo_m = [1.0, 0.0, -0.5], '
                            'hi_m = [1.5, 3.0, 0.5]}]'])
    d = build_drone(cf)
    assert d.avoidance is not None
    d.reset((0.0, 1.5, 0.0))
    d.armed = True
    dmin = math.inf
    for _ in range(3000):
        d.step(sticks_toward(0.0, 1.0), DT)
        dmin = min(dmin, 1.0 - d.x[0] - RADIUS)
    assert dmin >= D_SAFE - 0.03
    assert d.avoidance.summary()["workspace_obstacles"] == 1


def test_far_from_every_obstacle_the_sticks_pass_as_the_same_floats() -> None:
    G, q, _ = params_and_points(pillar_r(3.5, 3.5))
    x = state((-2.0, 1.5, -2.0), (-0.5, 0.0, 0.2))
    for u in (Sticks(0.3, 0.2, 0.1, 0.1), Sticks(-1.0, 1.0, 0.0, 0.0)):
        assert (govern(G, u.roll, u.pitch, u.yaw, u.thrust, x, [0.0] * 5, DT, q)
                == govern(G, u.roll, u.pitch, u.yaw, u.thrust, x, [0.0] * 5, DT))


def test_config_keys_are_read_and_misfits_are_refused() -> None:
    cf = CF.with_overrides(["master_avoidance.distance_m=0.7"])
    assert ObstacleAvoidanceConfig.from_section(cf.section("master_avoidance")).distance_m == 0.7
    with pytest.raises(ConfigError, match=r"master_avoidance\.distance_m.*> 0.*default\.toml"):
        ObstacleAvoidanceConfig.from_section(
            CF.with_overrides(["master_avoidance.distance_m=-1"]).section("master_avoidance"))
    with pytest.raises(ConfigError, match=r"master_avoidance\.enabled"):
        build_drone(CF.with_overrides(['master_avoidance.enabled="maybe"']))
    with pytest.raises(ConfigError, match=r"master_avoidance\.range_m"):
        build_drone(CF.with_overrides(["master_avoidance.range_m=0.3"]))
    from common.config.check import check_config
    from master.sections import SECTIONS

    with pytest.raises(ConfigError, match=r"unknown config key master_avoidance\.distanse_m"
                                          r".*did you mean master_avoidance\.distance_m"):
        check_config(CF.with_overrides(["master_avoidance.distanse_m=0.5"]), SECTIONS)


def test_the_avoidance_is_a_plain_object() -> None:
    d = build_drone(CF)
    pts = pillar_r(1.0, 0.0)
    av = ObstacleAvoidance(ObstacleAvoidanceConfig(), RADIUS, d.workspace, lambda: pts)
    av.refresh(0.0, (0.0, 1.5, 0.0))
    q = av.points((0.0, 1.5, 0.0))
    assert 0 < len(q) <= 74
    assert av.nearest_m == pytest.approx(1.0 - 0.15 - RADIUS, abs=0.02)
    assert av.point_reads == 1
