"""What the page draws of the occupancy map, and how it is made from the map's voxels.

The map (:mod:`common.world.occupancy`) lives in R (z up); the page is in V (y up). The
master sends the page a :class:`MapDraw`: only what changed since the last one, at most
``[map] draw_hz`` times a second.

* **3D** (the main view and, as the same scene, the first-person view): the occupied
  voxels as square points one voxel wide (viser ``add_point_cloud``), one point cloud
  per *tile*, a column of :data:`TILE_VOXELS` × :data:`TILE_VOXELS` voxels of the floor
  plan, so that a change re-sends its tile only. Coloured by height (a ramp from the
  floor to the ceiling) or by age (the time since the voxel's last return, from
  :data:`AGE_FRESH_RGB` to :data:`AGE_OLD_RGB` in :data:`AGE_STEPS` steps over
  ``[map] age_full_s``). Free and unknown space are not drawn in 3D.
* **Top views**: a raster of the floor plan, one cell per voxel column, with three
  states, over the voxels within ``[map] top_band_m`` of the drone's height (the slice
  of the room the pilot flies in; between the floor and ceiling layers): *occupied*
  when one of them is occupied, *free* when none is and one is free, *unknown* when the
  beams reached none (:func:`top_raster`). So the inside of a shelf is unknown, not
  free, though the beams crossed the air above it.
  :func:`master.ui.topview.draw_map_layer` draws unknown hatched grey, free as the
  plain floor and occupied dark.

Pure functions (numpy): the master makes the draws, the replay too, the page shows them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from common.maths.frames import vector_r_to_v
from common.maths.quaternion import Array

TILE_VOXELS = 10
"""A tile is a column of 10 × 10 voxels of the floor plan (1 m × 1 m at 0.1 m)."""
AGE_STEPS = 4
AGE_FRESH_RGB = (235, 70, 40)
AGE_OLD_RGB = (120, 130, 150)
HEIGHT_RAMP: tuple[tuple[int, int, int], ...] = (
    (48, 18, 59), (70, 107, 227), (40, 188, 235), (50, 241, 152), (164, 252, 60),
    (237, 208, 58), (251, 128, 34), (208, 47, 5))
"""A turbo-like ramp, floor (first) to ceiling (last)."""
COLOR_MODES = ("height", "age")

TileKey = tuple[int, int]
Cloud = tuple[NDArray[np.float32], NDArray[np.uint8]]
"""Points (n, 3) in V, float32, and their colours (n, 3), uint8."""


@dataclass(frozen=True)
class MapGeometry:
    """The grid: its corner ``lo_r`` in R, the voxel side, the shape (x, y, z) and the
    height band [floor, ceiling] of the room (R z) drawn."""

    lo_r: tuple[float, float, float]
    resolution_m: float
    shape: tuple[int, int, int]
    floor_z_m: float
    ceiling_z_m: float


@dataclass(frozen=True)
class MapDraw:
    """One update of the page's map: the tiles that changed (an empty cloud: nothing
    there any more), the whole top-view raster and the counts shown."""

    t_s: float
    geometry: MapGeometry
    tiles: dict[TileKey, Cloud] = field(default_factory=dict)
    raster: NDArray[np.uint8] | None = None
    counts: dict[str, int] = field(default_factory=dict)

    def merged(self, newer: MapDraw) -> MapDraw:
        """This update followed by ``newer``: what a page that missed this one needs."""
        return MapDraw(newer.t_s, newer.geometry, {**self.tiles, **newer.tiles},
                       newer.raster if newer.raster is not None else self.raster,
                       newer.counts or self.counts)


def tiles_of(indices: NDArray[np.integer], shape: tuple[int, int, int]) -> set[TileKey]:
    """The tiles holding the voxels of linear ``indices``."""
    if len(indices) == 0:
        return set()
    i, j, _ = np.unravel_index(np.asarray(indices, np.int64), shape)
    keys = np.unique(np.stack((i // TILE_VOXELS, j // TILE_VOXELS), axis=1), axis=0)
    return {(int(a), int(b)) for a, b in keys}


def all_tiles(shape: tuple[int, int, int]) -> set[TileKey]:
    nx, ny = (math.ceil(s / TILE_VOXELS) for s in shape[:2])
    return {(a, b) for a in range(nx) for b in range(ny)}


def drawn_layers(g: MapGeometry, floor_and_ceiling: bool) -> slice:
    """The z layers drawn: all, or those strictly between the floor's and the
    ceiling's (the room's own surfaces hide the scene)."""
    if floor_and_ceiling:
        return slice(0, g.shape[2])
    k0 = math.floor((g.floor_z_m - g.lo_r[2]) / g.resolution_m) + 1
    k1 = math.floor((g.ceiling_z_m - g.lo_r[2]) / g.resolution_m)
    return slice(max(k0, 0), max(min(k1, g.shape[2]), 0))


def height_colors(z_r: Array, g: MapGeometry) -> NDArray[np.uint8]:
    """The height ramp at heights ``z_r`` (floor to ceiling)."""
    span = max(g.ceiling_z_m - g.floor_z_m, 1e-6)
    u = np.clip((np.asarray(z_r) - g.floor_z_m) / span, 0.0, 1.0)
    idx = np.minimum((u * len(HEIGHT_RAMP)).astype(int), len(HEIGHT_RAMP) - 1)
    return np.asarray(HEIGHT_RAMP, np.uint8)[idx]


def age_step(age_s: Array, age_full_s: float) -> NDArray[np.int64]:
    """The age step 0 (fresh) … AGE_STEPS − 1 (old) of each age."""
    s = np.floor(np.nan_to_num(np.asarray(age_s, float), nan=np.inf) / age_full_s
                 * (AGE_STEPS - 1) + 0.5)
    return np.clip(np.nan_to_num(s, posinf=AGE_STEPS - 1), 0, AGE_STEPS - 1).astype(np.int64)


def age_colors(step: NDArray[np.int64]) -> NDArray[np.uint8]:
    w = (np.asarray(step, float) / (AGE_STEPS - 1))[:, None]
    c = (1.0 - w) * np.asarray(AGE_FRESH_RGB, float) + w * np.asarray(AGE_OLD_RGB, float)
    return np.round(c).astype(np.uint8)


def tile_cloud(key: TileKey, occupied: NDArray[np.bool_], g: MapGeometry, layers: slice,
               color_by: str, steps: NDArray[np.int64] | None) -> Cloud:
    """The occupied voxels of tile ``key`` as points in V and their colours; ``steps``:
    the age step of every voxel (``color_by = "age"``)."""
    a, b = key
    i0, j0 = a * TILE_VOXELS, b * TILE_VOXELS
    sub = occupied[i0:i0 + TILE_VOXELS, j0:j0 + TILE_VOXELS, layers]
    ijk = np.argwhere(sub) + np.array([i0, j0, layers.start])
    centres_r = np.asarray(g.lo_r) + (ijk + 0.5) * g.resolution_m
    if color_by == "age" and steps is not None:
        colors = age_colors(steps[ijk[:, 0], ijk[:, 1], ijk[:, 2]])
    else:
        colors = height_colors(centres_r[:, 2], g)
    return vector_r_to_v(centres_r).astype(np.float32), colors


def band_layers(g: MapGeometry, layers: slice, height_m: float | None,
                band_m: float) -> slice:
    """The z layers of ``layers`` within ``band_m`` of ``height_m`` (R z; None: all)."""
    if height_m is None or not math.isfinite(height_m):
        return layers
    k0 = math.floor((height_m - band_m - g.lo_r[2]) / g.resolution_m)
    k1 = math.floor((height_m + band_m - g.lo_r[2]) / g.resolution_m) + 1
    lo, hi = max(k0, layers.start), min(k1, layers.stop)
    return slice(lo, max(hi, lo))


def top_raster(states: NDArray[np.uint8], layers: slice) -> NDArray[np.uint8]:
    """Per column (x, y) of the grid: 2 occupied, 1 free, 0 unknown (module docstring),
    over the z ``layers``."""
    s = states[:, :, layers]
    out = np.zeros(s.shape[:2], np.uint8)
    out[(s == 1).any(axis=2)] = 1
    out[(s == 2).any(axis=2)] = 2
    return out
