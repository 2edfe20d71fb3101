"""The distance and ray-cast kernels of common/world/geometry.py against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.world.world import Obstacle, World

ROOM = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0]))
BOX = Obstacle("box", (1.0, 0.5, 1.0), size=(1.0, 0.6, 2.0), yaw_deg=30.0)
CYL = Obstacle("cylinder", (-1.5, 1.0, 1.2), radius=0.4, height=1.6)


def _inside(o: Obstacle, p: np.ndarray) -> np.ndarray:
    """Membership of the points p (n, 3) in the obstacle, from its definition."""
    d = p - np.asarray(o.center)
    if o.kind == "box":
        a = math.radians(o.yaw_deg)
        lx = math.cos(a) * d[:, 0] + math.sin(a) * d[:, 1]
        ly = -math.sin(a) * d[:, 0] + math.cos(a) * d[:, 1]
        h = 0.5 * np.asarray(o.size)
        return (np.abs(lx) <= h[0]) & (np.abs(ly) <= h[1]) & (np.abs(d[:, 2]) <= h[2])
    return (np.hypot(d[:, 0], d[:, 1]) <= o.radius) & (np.abs(d[:, 2]) <= o.height / 2)


@pytest.mark.parametrize("o", [BOX, CYL], ids=["box", "cylinder"])
def test_the_signed_distance_is_the_distance_to_the_sampled_surface(o: Obstacle) -> None:
    w = World.of("t", (o,), *ROOM)
    rng = np.random.default_rng(3)
    lo, hi = o.bounds()
    cloud = rng.uniform(lo - 0.01, hi + 0.01, (200_000, 3))
    inside = _inside(o, cloud)
    for p in rng.uniform(lo - 1.0, hi + 1.0, (60, 3)):
        d, _, k = w.distances(p)
        assert k == 0
        pin = _inside(o, p[None])[0]
        assert (d <= 1e-12) == pin, (p, d)
        # the nearest surface sample: the nearest point of the other side of the surface
        other = cloud[~inside] if pin else cloud[inside]
        brute = np.min(np.linalg.norm(other - p, axis=1))
        assert abs(abs(d) - brute) < 0.06, (p, d, brute)


@pytest.mark.parametrize("o", [BOX, CYL], ids=["box", "cylinder"])
def test_a_ray_stops_at_the_first_point_inside_the_obstacle(o: Obstacle) -> None:
    w = World.of("t", (o,), *ROOM)
    rng = np.random.default_rng(5)
    origins = rng.uniform([-3.5, -3.5, 0.2], [3.5, 3.5, 2.8], (300, 3))
    origins = origins[~_inside(o, origins)]
    target = rng.uniform(*o.bounds(), (len(origins), 3))
    dirs = target - origins
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t_hit = w.cast(origins, dirs, room=False)
    steps = np.linspace(0.0, 12.0, 6001)  # 2 mm along each ray
    hits = 0
    for o_i, d_i, t_i in zip(origins, dirs, t_hit, strict=True):
        pts = o_i + steps[:, None] * d_i
        ins = _inside(o, pts)
        if not ins.any():
            assert math.isinf(t_i)
            continue
        hits += 1
        assert abs(t_i - steps[np.argmax(ins)]) < 4e-3, (o_i, d_i, t_i)
    assert hits > len(origins) / 3  # rays aimed at the bounding box meet it often


def test_from_inside_the_room_every_ray_ends_on_its_boundary() -> None:
    w = World.empty(*ROOM)
    dirs = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    np.testing.assert_allclose(w.cast(np.array([1.0, -2.0, 1.0]), dirs),
                               [3.0, 5.0, 6.0, 2.0, 2.0, 1.0])
    d_obs, d_wall, k = w.distances(np.array([1.0, -3.5, 2.8]))
    assert math.isinf(d_obs) and k == -1
    assert d_wall == pytest.approx(0.2)  # the ceiling is nearer than the wall at y = -4


def test_the_nearest_of_several_obstacles_is_found() -> None:
    w = World.of("t", (BOX, CYL), *ROOM)
    d, _, k = w.distances(np.array([-1.5, 1.0, 2.5]))  # above the cylinder
    assert k == 1 and d == pytest.approx(2.5 - 2.0)
    t = w.cast(np.array([-3.0, 1.0, 1.2]), np.array([[1.0, 0.0, 0.0]]))
    assert t[0] == pytest.approx(3.0 - 1.5 - 0.4)
