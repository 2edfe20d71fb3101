"""A 3D occupancy map built from range scans: OctoMap's sensor model on a voxel grid.

The map covers a box in the real frame R (z up, metres) with cubic voxels of side
``resolution_m``. Each voxel holds the log-odds of being occupied (Hornung et al. 2013,
OctoMap, eq. 2 with the clamping of eq. 3):

    L(n | z_1:t) = max(min(L(n | z_1:t−1) + L(n | z_t), l_max), l_min),
    L(n | z_t) = l_hit = log(p_hit / (1 − p_hit))    the beam ended in n,
               = l_miss = log(p_miss / (1 − p_miss)) the beam passed through n,

with l_min, l_max the log-odds of the clamping thresholds: a clamped map stays able to
change when the world does. A voxel never touched by a beam is *unknown* (NaN); a known
voxel is *occupied* when its probability exceeds ``occupied_above`` and *free*
otherwise. The defaults are OctoMap's (p_hit 0.7, p_miss 0.4, clamping 0.1192 and
0.971, threshold 0.5).

:meth:`OccupancyMap.insert` integrates one :class:`common.world.sensor.Scan`, each beam
from its own origin (a scan sampled during a motion is not smeared): the voxels along
the beam are found by the 3D DDA of Amanatides and Woo (1987), exactly the voxels whose
interior the segment crosses; those before the end are misses, the end voxel is a hit.
A beam without a return (inf) carves free space up to ``no_return_carve_m`` (or the
per-beam limit given, ``no_return = "ignore"`` leaves it out); an invalid one (NaN) is
ignored; a return beyond ``max_range_m`` carves up to it and marks no end (OctoMap's
``maxrange``). As in OctoMap's ``insertPointCloud``, one scan updates a voxel once:
occupied wins over free, so the rays of one scan that converge near the sensor do not
count the same free voxel tens of times.

Memory is bounded by the box: a float32 log-odds, a float32 time of the last hit, a
uint8 flag and two int32 of scratch per voxel, 17 bytes a voxel, allocated once (an
8 × 8 × 3 m room at 0.1 m with a voxel of margin: 82 × 82 × 32 voxels, 3.7 MB). A box of more than
``max_voxels`` is refused when the map is built, never grown later. A dense grid beats
a hash or an octree here (benchmarks/occupancy.py measures OctoMap itself through
``pyoctomap`` and ``octomap-python``): the room is small and known, every lookup is one
index, and the numba kernel walks the rays without a call per voxel.

A plain object, usable from a notebook::

    from common.world.occupancy import OccupancyMap
    m = OccupancyMap.for_box(world.room_lo, world.room_hi)
    m.insert(sensor.scan(x))
    m.occupied_centers()          # (n, 3) in R
    m.state_at([[1.0, 0.0, 1.2]])  # UNKNOWN, FREE or OCCUPIED
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import Section, param, read_config
from common.maths.quaternion import Array
from common.world.geometry import _jit
from common.world.sensor import Scan

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
"""The three states of a voxel (:meth:`OccupancyMap.state_grid`, :meth:`state_at`)."""
NO_RETURN_MODES = ("carve", "ignore")
BYTES_PER_VOXEL = 17
"""float32 log-odds, float32 time of the last hit, uint8 flag, two int32 scratch."""


def logodds(p: float) -> float:
    """log(p / (1 − p))."""
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class OccupancyConfig:
    """The sensor model and limits of a map (OctoMap's defaults); ``[map]`` holds them."""

    resolution_m: float = param(0.1, gt=0.0, le=2.0, doc="side of a voxel")
    prob_hit: float = param(0.7, gt=0.5, lt=1.0, doc="P(occupied) of a beam's end voxel")
    prob_miss: float = param(0.4, gt=0.0, lt=0.5, doc="P(occupied) of a voxel a beam crossed")
    clamp_min: float = param(0.1192, gt=0.0, lt=1.0, doc="lower clamping threshold")
    clamp_max: float = param(0.971, gt=0.0, lt=1.0, doc="upper clamping threshold")
    occupied_above: float = param(0.5, gt=0.0, lt=1.0, doc="occupancy threshold")
    max_range_m: float = param(12.0, gt=0.0, doc="a return beyond carves only this far")
    no_return: str = param("carve", choices=NO_RETURN_MODES,
                           doc='"carve": a beam without a return carves free space')
    no_return_carve_m: float = param(4.0, gt=0.0,
                                     doc="how far a beam without a return carves")
    max_voxels: int = param(20_000_000, gt=0, doc="a bigger box is refused")

    @classmethod
    def from_section(cls, sec: Section) -> OccupancyConfig:
        c = read_config(cls, sec)
        if not c.clamp_min < c.occupied_above < c.clamp_max:
            raise sec.fail("occupied_above", f"must lie between clamp_min ({c.clamp_min:g}) "
                           f"and clamp_max ({c.clamp_max:g}), got {c.occupied_above:g}")
        return c

    @property
    def l_hit(self) -> float:
        return logodds(self.prob_hit)

    @property
    def l_miss(self) -> float:
        return logodds(self.prob_miss)

    @property
    def l_min(self) -> float:
        return logodds(self.clamp_min)

    @property
    def l_max(self) -> float:
        return logodds(self.clamp_max)

    @property
    def l_occ(self) -> float:
        return logodds(self.occupied_above)


@dataclass(frozen=True)
class InsertResult:
    """What one :meth:`OccupancyMap.insert` did: beams used, voxels updated, the linear
    indices of the voxels whose state changed (to draw), and its cost."""

    beams: int
    updated: int
    changed: NDArray[np.int32]
    compute_s: float


# -- the kernels ---------------------------------------------------------------------------
@_jit
def _clip_segment(o: Array, d: Array, length: float, lo: Array, hi: Array
                  ) -> tuple[float, float]:
    """The part [t0, t1] of o + t d, 0 ≤ t ≤ length, inside the box [lo, hi] (slabs);
    t0 > t1 when it misses."""
    t0, t1 = 0.0, length
    for a in range(3):
        if d[a] != 0.0:
            ta = (lo[a] - o[a]) / d[a]
            tb = (hi[a] - o[a]) / d[a]
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
        elif o[a] < lo[a] or o[a] > hi[a]:
            return 1.0, 0.0
    return t0, t1


@_jit
def _walk(o: Array, d: Array, t0: float, t1: float, lo: Array, res: float,
          shape: NDArray[np.int64], out: NDArray[np.int64]) -> int:
    """Amanatides–Woo: the voxels (linear indices, in order) that o + t d crosses for
    t0 ≤ t ≤ t1 (already inside the grid), written to ``out``; their count."""
    ny, nz = shape[1], shape[2]
    idx = np.empty(3, np.int64)
    step = np.empty(3, np.int64)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    p = o + t0 * d
    for a in range(3):
        i = math.floor((p[a] - lo[a]) / res)
        idx[a] = min(max(i, 0), shape[a] - 1)
        if d[a] > 0.0:
            step[a] = 1
            t_max[a] = t0 + (lo[a] + (idx[a] + 1) * res - p[a]) / d[a]
            t_delta[a] = res / d[a]
        elif d[a] < 0.0:
            step[a] = -1
            t_max[a] = t0 + (lo[a] + idx[a] * res - p[a]) / d[a]
            t_delta[a] = -res / d[a]
        else:
            step[a] = 0
            t_max[a] = math.inf
            t_delta[a] = math.inf
    n = 0
    cap = out.shape[0]
    while n < cap:
        out[n] = (idx[0] * ny + idx[1]) * nz + idx[2]
        n += 1
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        if t_max[a] >= t1:
            break
        idx[a] += step[a]
        if idx[a] < 0 or idx[a] >= shape[a]:
            break
        t_max[a] += t_delta[a]
    return n


@_jit
def _integrate(origins: Array, dirs: Array, ranges: Array, carve_m: Array, t_s: Array,
               max_range: float, carve_no_return: bool, lo: Array, hi: Array, res: float,
               shape: NDArray[np.int64], logodds_: NDArray[np.float32],
               t_hit: NDArray[np.float32], mark: NDArray[np.uint8], l_hit: float,
               l_miss: float, l_min: float, l_max: float, l_occ: float,
               touched: NDArray[np.int32], changed: NDArray[np.int32],
               counts: NDArray[np.int64]) -> tuple[int, int, int]:
    """One scan into the grid (module docstring): returns (beams used, voxels updated,
    voxels whose state changed); ``counts`` = [free, occupied] is kept up to date."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    cap = 4 * (nx + ny + nz) + 8
    ray = np.empty(cap, np.int64)
    n_touched = 0
    beams = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if math.isnan(r):
            continue
        hit = True
        if math.isinf(r):
            if not carve_no_return:
                continue
            r = min(carve_m[i], max_range)
            hit = False
        elif r > max_range:
            r = max_range
            hit = False
        o = origins[i]
        d = dirs[i]
        beams += 1
        t0, t1 = _clip_segment(o, d, r, lo, hi)
        if t0 > t1:
            continue
        end = -1
        if hit and t1 >= r:  # the end point lies in the grid
            e = o + r * d
            ex = min(max(math.floor((e[0] - lo[0]) / res), 0), nx - 1)
            ey = min(max(math.floor((e[1] - lo[1]) / res), 0), ny - 1)
            ez = min(max(math.floor((e[2] - lo[2]) / res), 0), nz - 1)
            end = (ex * ny + ey) * nz + ez
        n = _walk(o, d, t0, t1, lo, res, shape, ray)
        for k in range(n):
            v = ray[k]
            if v == end:
                continue
            if mark[v] == 0:
                mark[v] = 1
                touched[n_touched] = v
                n_touched += 1
        if end >= 0:
            if mark[end] == 0:
                touched[n_touched] = end
                n_touched += 1
            mark[end] = 2
            t_hit[end] = t_s[i]
    n_changed = 0
    for k in range(n_touched):
        v = touched[k]
        old = logodds_[v]
        was = 0 if math.isnan(old) else (2 if old > l_occ else 1)
        base = 0.0 if math.isnan(old) else old
        new = base + (l_hit if mark[v] == 2 else l_miss)
        new = min(max(new, l_min), l_max)
        logodds_[v] = new
        mark[v] = 0
        now = 2 if new > l_occ else 1
        if now != was:
            if was == 1:
                counts[0] -= 1
            elif was == 2:
                counts[1] -= 1
            counts[now - 1] += 1
            changed[n_changed] = v
            n_changed += 1
    return beams, n_touched, n_changed


@_jit
def _walk_segment(o: Array, d: Array, length: float, lo: Array, hi: Array, res: float,
                  shape: NDArray[np.int64], out: NDArray[np.int64]) -> int:
    """The voxels that the segment o + t d, 0 ≤ t ≤ length, crosses (for tests)."""
    t0, t1 = _clip_segment(o, d, length, lo, hi)
    if t0 > t1:
        return 0
    return _walk(o, d, t0, t1, lo, res, shape, out)


class OccupancyMap:
    """A log-odds voxel grid over the box [lo, hi) of R (module docstring)."""

    def __init__(self, lo: ArrayLike, hi: ArrayLike,
                 config: OccupancyConfig | None = None) -> None:
        self.config = c = config if config is not None else OccupancyConfig()
        lo_a, hi_a = np.asarray(lo, float).reshape(3), np.asarray(hi, float).reshape(3)
        if np.any(hi_a <= lo_a):
            raise ValueError(f"the map's box must have hi > lo, got lo {lo_a.tolist()}, "
                             f"hi {hi_a.tolist()}")
        res = c.resolution_m
        self.shape = np.ceil((hi_a - lo_a) / res - 1e-9).astype(np.int64)
        n = int(np.prod(self.shape))
        if n > c.max_voxels:
            raise ValueError(
                f"the map's box {lo_a.tolist()}..{hi_a.tolist()} at {res:g} m is {n} voxels "
                f"({n * BYTES_PER_VOXEL / 1e6:.0f} MB), more than max_voxels = {c.max_voxels}: "
                f"raise [map] resolution_m or max_voxels")
        self.lo = lo_a
        self.hi = lo_a + self.shape * res
        self.resolution_m = res
        self._logodds = np.full(n, np.nan, np.float32)
        self._t_hit = np.full(n, np.nan, np.float32)
        self._mark = np.zeros(n, np.uint8)
        self._touched = np.empty(n, np.int32)  # scratch of one insert: voxels it updates
        self._changed = np.empty(n, np.int32)  # and those whose state changed
        self._counts = np.zeros(2, np.int64)  # free, occupied
        self._l = (c.l_hit, c.l_miss, c.l_min, c.l_max, c.l_occ)
        self.scans = 0
        self.beams = 0

    @classmethod
    def for_box(cls, lo: ArrayLike, hi: ArrayLike, config: OccupancyConfig | None = None,
                margin_voxels: int = 1) -> OccupancyMap:
        """A map of the room [lo, hi] with ``margin_voxels`` around it, so that returns
        on its walls, floor and ceiling (noise either side) stay in the grid."""
        c = config if config is not None else OccupancyConfig()
        m = margin_voxels * c.resolution_m
        return cls(np.asarray(lo, float) - m, np.asarray(hi, float) + m, c)

    # -- integration --------------------------------------------------------------------
    def insert(self, scan: Scan, no_return_m: float | ArrayLike | None = None,
               stamp_s: float | None = None) -> InsertResult:
        """Integrate one scan, each beam at its own origin; ``no_return_m``: how far each
        beam without a return carves (a number or one per beam; default the config's).
        The voxels hit keep the beams' sample times (:meth:`hit_times`), or ``stamp_s``
        when given (a caller whose clock is not the scan's: the master's session time)."""
        t0 = time.perf_counter()
        c = self.config
        n = len(scan.ranges_m)
        carve = np.broadcast_to(np.asarray(
            c.no_return_carve_m if no_return_m is None else no_return_m, float), (n,))
        l_hit, l_miss, l_min, l_max, l_occ = self._l
        beams, updated, n_changed = _integrate(
            np.ascontiguousarray(scan.origins_r, float),
            np.ascontiguousarray(scan.directions_r, float),
            np.ascontiguousarray(scan.ranges_m, float), np.ascontiguousarray(carve),
            np.ascontiguousarray(scan.t_s, float) if stamp_s is None
            else np.full(n, float(stamp_s)), c.max_range_m, c.no_return == "carve",
            self.lo, self.hi, self.resolution_m, self.shape, self._logodds, self._t_hit,
            self._mark, l_hit, l_miss, l_min, l_max, l_occ, self._touched, self._changed,
            self._counts)
        self.scans += 1
        self.beams += beams
        return InsertResult(beams, updated, self._changed[:n_changed].copy(),
                            time.perf_counter() - t0)

    # -- queries ------------------------------------------------------------------------
    @property
    def voxels(self) -> int:
        """Voxels in the grid."""
        return len(self._logodds)

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the grid (fixed at construction)."""
        return int(self._logodds.nbytes + self._t_hit.nbytes + self._mark.nbytes
                   + self._touched.nbytes + self._changed.nbytes)

    def counts(self) -> dict[str, int]:
        """Voxels free, occupied and unknown."""
        free, occ = (int(v) for v in self._counts)
        return {"free": free, "occupied": occ, "unknown": self.voxels - free - occ}

    def bounds(self) -> tuple[Array, Array]:
        """The grid's box (lo, hi) in R (whole voxels)."""
        return self.lo.copy(), self.hi.copy()

    def state_grid(self) -> NDArray[np.uint8]:
        """UNKNOWN / FREE / OCCUPIED per voxel, shape ``self.shape`` (indices i, j, k
        along x, y, z)."""
        lo = self._logodds
        out = np.full(lo.shape, UNKNOWN, np.uint8)
        known = ~np.isnan(lo)
        out[known] = FREE
        out[known & (lo > self._l[4])] = OCCUPIED
        return out.reshape(tuple(self.shape))

    def probability_grid(self) -> Array:
        """P(occupied) per voxel (NaN: unknown), shape ``self.shape``."""
        return (1.0 / (1.0 + np.exp(-self._logodds.astype(float)))).reshape(tuple(self.shape))

    def hit_times(self) -> NDArray[np.float32]:
        """The sample time of the last return in each voxel (NaN: never), ``self.shape``."""
        return self._t_hit.reshape(tuple(self.shape))

    def index_of(self, points_r: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """(i, j, k) of the voxels holding the points (n, 3), and which are in the grid."""
        p = np.asarray(points_r, float).reshape(-1, 3)
        ijk = np.floor((p - self.lo) / self.resolution_m).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1)
        return ijk, inside

    def state_at(self, points_r: ArrayLike) -> NDArray[np.uint8]:
        """The state of the voxel at each point (n, 3); UNKNOWN outside the grid."""
        ijk, inside = self.index_of(points_r)
        out = np.full(len(ijk), UNKNOWN, np.uint8)
        g = self.state_grid()
        i = ijk[inside]
        out[inside] = g[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def centers_of(self, ijk: ArrayLike) -> Array:
        """Voxel centres (n, 3) in R of voxel indices (n, 3)."""
        return self.lo + (np.asarray(ijk, float) + 0.5) * self.resolution_m

    def occupied_centers(self) -> Array:
        """Centres (n, 3) in R of the occupied voxels."""
        return self.centers_of(np.argwhere(self.state_grid() == OCCUPIED))

    def free_centers(self) -> Array:
        """Centres (n, 3) in R of the free voxels."""
        return self.centers_of(np.argwhere(self.state_grid() == FREE))


def ray_voxels(o: ArrayLike, d: ArrayLike, length: float, lo: ArrayLike, shape: ArrayLike,
               res: float) -> NDArray[np.int64]:
    """The voxels (i, j, k), in order, that the segment o + t d (d a unit vector),
    0 ≤ t ≤ length, crosses in the grid of ``shape`` voxels of ``res`` from ``lo``: the
    Amanatides–Woo walk of :meth:`OccupancyMap.insert`."""
    sh = np.asarray(shape, np.int64)
    lo_a = np.asarray(lo, float)
    out = np.empty(4 * int(sh.sum()) + 8, np.int64)
    n = _walk_segment(np.asarray(o, float), np.asarray(d, float), float(length), lo_a,
                      lo_a + sh * res, float(res), sh, out)
    lin = out[:n]
    return np.stack(np.unravel_index(lin, tuple(sh)), axis=1)
