"""How well a map matches the world it was built in (real frame R): for tests, the example
and the benchmarks, never for the master (which does not know the world).

* **precision**: the share of the occupied voxels that lie on a surface: their centre
  within ``tol_m`` (default one voxel) of an obstacle, a wall, the ceiling or the floor;
  the rest are *false*: occupied in the map, free in the truth (the issue's ≤ 2 %);
* **coverage**: of the voxels holding the true surface points that the beams reached
  (the noise-free ends of the same beams), the share marked occupied (the issue's
  ≥ 90 % of the obstacle surface within sensor reach); strictly (that very voxel), and
  within one voxel (it or one of its 26 neighbours: the tolerance of the precision).
  The strict share is lower because a noisy return (σ 1-3 cm) lands in the neighbour
  of a surface voxel near its faces, and a beam grazing a wall later carves a voxel
  that another beam had hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from common.maths.quaternion import Array
from common.world.occupancy import OCCUPIED, OccupancyMap
from common.world.sensor import Scan
from common.world.world import World


def surface_distance(world: World, points_r: Array) -> Array:
    """Unsigned distance (n,) from each point to the nearest surface: an obstacle, a side
    wall, the ceiling or the floor."""
    p = np.asarray(points_r, float).reshape(-1, 3)
    out = np.empty(len(p))
    floor = world.lo[2]
    for i, q in enumerate(p):
        d_obs, d_wall, _ = world.distances(q)
        out[i] = min(abs(d_obs), abs(d_wall), abs(q[2] - floor))
    return out


def true_ends(world: World, scans: list[Scan], max_range_m: float,
              obstacles_only: bool = False) -> Array:
    """The noise-free end points (n, 3) of the beams of ``scans`` that return within
    ``max_range_m`` (``obstacles_only``: those on an obstacle, not the room's walls,
    floor or ceiling)."""
    ends = []
    for s in scans:
        ok = ~np.isnan(s.ranges_m)
        o, d = s.origins_r[ok], s.directions_r[ok]
        t = world.cast(o, d)
        keep = np.isfinite(t) & (t <= max_range_m)
        if obstacles_only:
            keep &= world.cast(o, d, room=False) <= t + 1e-9
        ends.append(o[keep] + d[keep] * t[keep, None])
    return np.concatenate(ends) if ends else np.zeros((0, 3))


@dataclass(frozen=True)
class MapAccuracy:
    occupied: int
    on_surface: int
    surface_voxels: int
    surface_occupied: int
    surface_near_occupied: int

    @property
    def precision(self) -> float:
        """Share of the occupied voxels on a surface."""
        return self.on_surface / self.occupied if self.occupied else 1.0

    @property
    def false_occupied(self) -> float:
        """Share of the occupied voxels that are free in the truth."""
        return 1.0 - self.precision

    @property
    def coverage(self) -> float:
        """Share of the surface voxels the beams reached that are occupied."""
        return self.surface_occupied / self.surface_voxels if self.surface_voxels else 1.0

    @property
    def coverage_within_voxel(self) -> float:
        """Share of the surface voxels the beams reached with an occupied voxel within one
        voxel (themselves or a neighbour)."""
        return (self.surface_near_occupied / self.surface_voxels if self.surface_voxels
                else 1.0)

    def as_dict(self) -> dict[str, float | int]:
        return {"occupied_voxels": self.occupied, "precision": round(self.precision, 4),
                "false_occupied": round(self.false_occupied, 4),
                "surface_voxels": self.surface_voxels, "coverage": round(self.coverage, 4),
                "coverage_within_voxel": round(self.coverage_within_voxel, 4)}


def map_accuracy(m: OccupancyMap, world: World, scans: list[Scan],
                 tol_m: float | None = None, obstacles_only: bool = False) -> MapAccuracy:
    """The map ``m`` built from ``scans`` against ``world`` (module docstring); the
    coverage of the obstacles' surface alone with ``obstacles_only``."""
    tol = m.resolution_m if tol_m is None else tol_m
    occ = m.occupied_centers()
    on = int(np.count_nonzero(surface_distance(world, occ) <= tol)) if len(occ) else 0
    ends = true_ends(world, scans, m.config.max_range_m, obstacles_only)
    ijk, inside = m.index_of(ends)
    cells = np.unique(ijk[inside], axis=0)
    occupied = m.state_grid() == OCCUPIED
    near = dilate(occupied)
    i, j, k = cells.T if len(cells) else (np.zeros(0, int),) * 3
    return MapAccuracy(len(occ), on, len(cells), int(np.count_nonzero(occupied[i, j, k])),
                       int(np.count_nonzero(near[i, j, k])))


def dilate(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``mask`` grown by one voxel in each of the 26 directions."""
    pad = np.pad(mask, 1)
    out = np.zeros_like(mask)
    nx, ny, nz = mask.shape
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            for dz in (0, 1, 2):
                out |= pad[dx:dx + nx, dy:dy + ny, dz:dz + nz]
    return out
