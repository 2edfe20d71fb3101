"""The obstacles of a world as a map would hold them: the centres of the cells of a grid
that the obstacles' surfaces pass through (points in R), for the master's avoidance
(:mod:`common.control.obstacle_avoidance`) without a slave, a sensor or a map.

The tests' truth: only tests import the world (``tests/master/test_spawn_world.py``)."""

from __future__ import annotations

from functools import cache

import numpy as np

from common.maths.quaternion import Array
from common.world.world import World

ROOM_LO_R, ROOM_HI_R = (-4.0, -4.0, 0.0), (4.0, 4.0, 3.0)
"""The ``[workspace]`` box of ``configs/default.toml`` in R."""


def surface_cells(world: World, cell_m: float = 0.1) -> Array:
    """(n, 3) centres (R) of the ``cell_m`` cells within half a cell of an obstacle's
    surface: a one-cell shell, as an occupancy map carves it (the box's faces left out)."""
    lo, hi = world.lo, world.hi
    axes = [np.arange(a + 0.5 * cell_m, b, cell_m) for a, b in zip(lo, hi, strict=True)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    keep = np.zeros(len(P), dtype=bool)
    for o in world.obstacles:  # only the cells near each obstacle's bounding box
        blo, bhi = o.bounds()
        near = np.all((P >= blo - cell_m) & (P <= bhi + cell_m), axis=1)
        idx = np.nonzero(near)[0]
        one = World.of("one", (o,), lo, hi)
        d = np.array([one.distances(P[i])[0] for i in idx])
        keep[idx[np.abs(d) <= 0.5 * cell_m]] = True
    return P[keep]


@cache
def world_cells(name: str, cell_m: float = 0.1) -> Array:
    """:func:`surface_cells` of a shipped world (``configs/worlds/NAME.toml``), cached."""
    w = World.load(f"configs/worlds/{name}.toml", ROOM_LO_R, ROOM_HI_R)
    pts = surface_cells(w, cell_m)
    pts.setflags(write=False)
    return pts
