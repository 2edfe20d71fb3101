"""Master-side obstacle avoidance: the known obstacles as walls of the envelope (docs/world.md).

The virtual drone brakes for the obstacles the master knows — the occupied cells of its
map (points in the real frame R, z up) and the ``[workspace]`` obstacles it has always
drawn (boxes in V) — as it brakes for the walls of the box (design §8), in the spirit of
PX4's CollisionPrevention (``CP_DIST``, ``CP_DELAY``, ``CP_GUIDE_ANG``). All here is in
the virtual frame V (y up); a map's points are turned into V once, with q_r←v* (3.11).

1. **Bins** (MAVLink ``OBSTACLE_DISTANCE``-like). Around the drone's position p, the
   directions are cut into ``bins`` horizontal sectors about the up axis y_v (72 of 5°,
   for the points within 45° of the horizontal) plus an *up* and a *down* bin (the
   points above and below those 45°). Each bin keeps its nearest point q_k (3D
   distance), so a wall, a pillar or a shelf top is represented by at most 74 points
   whatever the map's size. The bins are refreshed every ``bins_period_s`` of the
   drone's time; between refreshes the q_k stay where they are in space (they are
   obstacle points, not distances), so the bound below follows the drone's motion
   exactly and is continuous in its state and the sticks.

2. **The bound** (in :func:`common.control.envelope_governor.govern`, step 4b), one
   barrier per bin point q_k, with the walls' braking curve v_b and gain k_w (the
   envelope's a_b; the blend speed c = ``blend_speed_m_s``). With Δ = p − q_k,
   m = Δ/‖Δ‖ (away from the point), h = ‖Δ‖ − R (R = r + d_safe: r the airframe's
   radius ``[vehicle] radius_m``, d_safe = ``distance_m``, surface to surface like
   ``CP_DIST``), u = −m·ξ̇ the approach speed and h_d = h − τ_d max(u, 0) (τ_d =
   ``delay_s``, ``CP_DELAY``), the exact second derivative of ‖Δ‖ gives

       −m·a ≤ k_w (v_b(h_d) − u) − v_b'(h_d) u + v_t²/‖Δ‖ − max(−m·e, 0),

   v_t²/‖Δ‖ the centripetal term of the motion past the point (v_t the speed across m)
   and e the tilt loop's lag error (the position and velocity are taken a lag ahead,
   as for the walls). So the drone stops at h = 0, ``distance_m`` from the surface,
   with a continuous deceleration. For a point above or below, the bound caps (floors)
   the vertical demand first (all of it while it leaves room, its share m_y² while it
   brakes); the horizontal demand is then projected along m_h, two passes over the
   points in a fixed order. Far from everything (h beyond ``range_m`` − R − 1 m) a
   point's bound fades out continuously, and with no point near the sticks pass
   unchanged (the same floats).

   **Sliding and backing away** (the part ``CP_GUIDE_ANG`` plays in PX4, which turns
   the setpoint toward freer bins). Only components toward a point are cut: a demand
   away from every point (at rest or moving away, beyond the distance) is never changed.
   Along a wall the centripetal term lets the cells beside the wall's normal be passed
   at speed; at the exact distance they still brake a little and push the drone off by
   a few cm/s (measured: 93 % of the free speed along a wall with the stick along it,
   73 % with the stick also pushing into it). A vertical demand that a point above or
   below blocks slides along that point's surface (the governor's step 4c, gain
   ``slide_gain``): a landing beside a shelf's top edge slides off it and goes on down.

**No data.** The master's map knows occupied, free and unknown space; only what it has
seen occupied is an obstacle here: unknown space is free (as PX4 with
``CP_GO_NO_DATA = 1``). Refusing motion into the unknown would pin the virtual drone
on the floor until the first scans came back; the slave, whose own barrier refuses
motion into sectors its sensor has not covered (``CP_GO_NO_DATA = 0``), is the last
barrier there.

**The box's own faces.** Points within ``room_margin_m`` of the workspace box's walls,
floor or ceiling are left out: the envelope already brakes for the box shrunk by its
margin, and the floor is the ground the drone lands on (a map sees the floor too).

A plain object, usable from a notebook::

    av = ObstacleAvoidance(ObstacleAvoidanceConfig(), radius_m=0.26, workspace=ws,
                           points_r=lambda: occupancy_map.occupied_centers())
    av.refresh(t_s, position_v)          # the bins around the drone
    q = av.points(position_v)            # what the governor brakes for (m ≤ 74, 3)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import Section, param, read_config
from common.control.workspace import Box, Workspace
from common.maths.frames import vector_r_to_v
from common.maths.quaternion import Array

ObstaclePoints = Callable[[], NDArray[np.float64]]
"""The obstacles the master knows, as an (n, 3) array of points in the real frame R
(z up, metres): e.g. ``OccupancyMap.occupied_centers`` (the occupied cells' centres)."""

MODES = ("auto", "off")
NO_POINTS = np.zeros((0, 3))
"""What :meth:`ObstacleAvoidance.points` returns with nothing to avoid: no bound."""


@dataclass(frozen=True)
class ObstacleAvoidanceConfig:
    """``[master_avoidance]``: the virtual drone's braking for the obstacles the master
    knows (module docstring). The slave's ``[avoidance]`` is its own last barrier, from
    its own sensor; the two are independent."""

    enabled: str = param("auto", choices=MODES,
                         doc='"auto": on whenever the master knows an obstacle (its map, or '
                             '[workspace] obstacles); "off": never')
    distance_m: float = param(0.5, gt=0, unit="m", doc="stop this far from an obstacle's "
                                                      "surface (PX4 CP_DIST)")
    delay_s: float = param(0.1, ge=0, unit="s", doc="the approach speed times this is "
                                                   "kept free too (PX4 CP_DELAY)")
    bins: int = param(72, ge=8, le=360, doc="horizontal sectors (OBSTACLE_DISTANCE: 72), "
                                            "plus one up and one down")
    blend_speed_m_s: float = param(0.3, gt=0, doc="c of the braking curve "
                                                 "sqrt(2 a_b h + c²) − c toward a point")
    range_m: float = param(4.0, gt=0, unit="m", doc="points farther than this from the "
                                                   "drone are not braked for")
    room_margin_m: float = param(0.15, ge=0, unit="m", doc="points this close to the "
                                                          "box's faces are the box's")
    box_spacing_m: float = param(0.1, gt=0, unit="m", doc="[workspace] obstacles are "
                                                         "sampled on their faces this fine")
    bins_period_s: float = param(0.02, gt=0, unit="s", doc="the bins are refreshed this "
                                                          "often (drone time)")
    points_period_s: float = param(0.5, gt=0, unit="s", doc="the map's points are read "
                                                           "this often")
    slide_gain: float = param(1.0, ge=0, doc="the part of a vertical demand that a point "
                                            "above or below blocks is turned along its "
                                            "surface, this much (0: off)")

    @classmethod
    def from_section(cls, sec: Section) -> ObstacleAvoidanceConfig:
        cfg = read_config(cls, sec)
        if cfg.range_m <= cfg.distance_m:
            raise sec.fail("range_m", f"must be > distance_m ({cfg.distance_m:g}), got "
                                      f"{cfg.range_m:g}")
        return cfg


def box_surface_points(box: Box, spacing_m: float) -> Array:
    """Points on the six faces of ``box`` (V), at most ``spacing_m`` apart: how a
    ``[workspace]`` obstacle enters the same bins as a map's occupied cells."""
    axes = [np.linspace(lo, hi, max(2, math.ceil((hi - lo) / spacing_m) + 1))
            for lo, hi in zip(box.lo.tolist(), box.hi.tolist(), strict=True)]
    out = []
    for i in range(3):
        j, k = [a for a in range(3) if a != i]
        A, B = np.meshgrid(axes[j], axes[k], indexing="ij")
        for side in (box.lo[i], box.hi[i]):
            P = np.empty((A.size, 3))
            P[:, i], P[:, j], P[:, k] = side, A.ravel(), B.ravel()
            out.append(P)
    return np.unique(np.concatenate(out), axis=0)


def inside_room(points_v: Array, workspace: Workspace, margin_m: float) -> Array:
    """The points of ``points_v`` (V) farther than ``margin_m`` from every face of the
    box: the others are the box's walls, floor or ceiling (module docstring)."""
    lo, hi = workspace.lo + margin_m, workspace.hi - margin_m
    keep = np.all((points_v > lo) & (points_v < hi), axis=1)
    return points_v[keep]


def nearest_in_bins(P: Array, px: float, py: float, pz: float, n_bins: int, range_m: float,
                    best_r: Array, best_i: NDArray[np.int64]) -> None:
    """For each bin around (px, py, pz) (module docstring, 1), the index into ``P`` of
    its nearest point within ``range_m`` (−1: none) in ``best_i`` and its distance in
    ``best_r`` (both n_bins + 2 long: the horizontal sectors, then up, then down). One
    pass over the points, in the subset numba compiles (compiled when numba is there)."""
    for k in range(n_bins + 2):
        best_r[k] = math.inf
        best_i[k] = -1
    two_pi = 2.0 * math.pi
    for i in range(P.shape[0]):
        dx, dy, dz = P[i, 0] - px, P[i, 1] - py, P[i, 2] - pz
        r2 = dx * dx + dy * dy + dz * dz
        if r2 > range_m * range_m:
            continue
        r = math.sqrt(r2)
        horiz = math.sqrt(dx * dx + dz * dz)
        if dy > horiz:
            k = n_bins
        elif -dy > horiz:
            k = n_bins + 1
        else:
            az = math.atan2(dz, dx) % two_pi
            k = min(int(az * n_bins / two_pi), n_bins - 1)
        if r < best_r[k]:
            best_r[k] = r
            best_i[k] = i


try:  # the one loop here that runs over every point: compiled when numba is there
    import numba

    nearest_in_bins = numba.njit(cache=True, error_model="numpy")(nearest_in_bins)
except ImportError:  # pragma: no cover - numba is a dependency; plain Python works too
    pass


def bin_points(points_v: Array, p: ArrayLike, n_bins: int, range_m: float) -> Array:
    """The nearest point of ``points_v`` in each bin around ``p`` (module docstring,
    1): ``n_bins`` horizontal sectors about y_v, then up, then down; (m ≤ n_bins + 2, 3),
    only the bins holding a point within ``range_m``."""
    P = np.ascontiguousarray(points_v, dtype=np.float64)
    p = np.asarray(p, float)
    best_r = np.empty(n_bins + 2)
    best_i = np.empty(n_bins + 2, dtype=np.int64)
    nearest_in_bins(P, float(p[0]), float(p[1]), float(p[2]), n_bins, float(range_m),
                    best_r, best_i)
    return P[best_i[best_i >= 0]]


class ObstacleAvoidance:
    """The known obstacles around the virtual drone (module docstring): bins refreshed
    by :meth:`refresh`, the field the governor brakes with from :meth:`field`, and what
    was seen (nearest distance, time at the limit, interventions) for the summary and the
    page."""

    def __init__(self, config: ObstacleAvoidanceConfig, radius_m: float,
                 workspace: Workspace, points_r: ObstaclePoints | None = None) -> None:
        self.cfg = config
        self.radius_m = radius_m
        self.R_m = radius_m + config.distance_m
        self.workspace = workspace
        self.points_r = points_r
        self._box_points = (np.concatenate([box_surface_points(b, config.box_spacing_m)
                                            for b in workspace.obstacles])
                            if workspace.obstacles else np.zeros((0, 3)))
        self.points_v = self._box_points
        self.bins_v = np.zeros((0, 3))
        self._t_bins = -math.inf
        self._t_points = -math.inf
        self.reset_stats()

    def reset_stats(self) -> None:
        #: the smallest distance between the drone's surface and a known obstacle point
        self.min_distance_m: float | None = None
        #: the latest such distance (None: nothing known within range)
        self.nearest_m: float | None = None
        self.time_at_limit_s = 0.0
        self.interventions = 0      # times the bound began to act
        self.acting = False         # the bound acted in the latest step
        self.point_reads = 0

    @property
    def enabled(self) -> bool:
        return self.cfg.enabled != "off"

    def set_source(self, points_r: ObstaclePoints | None) -> None:
        """Plug in (or out) the map's occupied points (read at the next refresh)."""
        self.points_r = points_r
        self._t_points = -math.inf

    def _read_points(self) -> None:
        pts = self._box_points
        if self.points_r is not None:
            raw = np.asarray(self.points_r(), float).reshape(-1, 3)
            self.point_reads += 1
            if len(raw):
                mapped = inside_room(vector_r_to_v(raw), self.workspace,
                                     self.cfg.room_margin_m)
                pts = np.concatenate([pts, mapped]) if len(pts) else mapped
        self.points_v = pts

    def refresh(self, t_s: float, p: ArrayLike, force: bool = False) -> None:
        """Re-read the map's points every ``points_period_s`` and re-bin them around
        ``p`` (V) every ``bins_period_s`` of the drone's time ``t_s``."""
        if not self.enabled:
            return
        if force or t_s - self._t_points >= self.cfg.points_period_s or t_s < self._t_points:
            self._read_points()
            self._t_points = t_s
            force = True
        if force or t_s - self._t_bins >= self.cfg.bins_period_s or t_s < self._t_bins:
            self.bins_v = np.ascontiguousarray(bin_points(
                self.points_v, np.asarray(p, float), self.cfg.bins, self.cfg.range_m))
            self._t_bins = t_s

    def governor_terms(self) -> tuple[float, float, float, float, float]:
        """(τ_d, fade, R, c, k_sl) for :func:`~common.control.envelope_governor.pack_governor`:
        the delay, the h beyond which a point's bound fades out (a metre before
        ``range_m``), the safety radius r + d_safe, the braking curve's blend speed and
        the slide's gain."""
        return (self.cfg.delay_s, max(self.cfg.range_m - self.R_m - 1.0, 0.0), self.R_m,
                self.cfg.blend_speed_m_s, self.cfg.slide_gain)

    def points(self, p: ArrayLike) -> Array:
        """The bins' points (V) the governor brakes for at ``p``, and the nearest
        distance (:attr:`nearest_m`, :attr:`min_distance_m`) booked."""
        q = self.bins_v
        if not self.enabled or len(q) == 0:
            self.nearest_m = None
            return NO_POINTS
        d = q - np.asarray(p, float)
        self.nearest_m = float(np.sqrt(np.einsum("ij,ij->i", d, d)).min()) - self.radius_m
        if self.min_distance_m is None or self.nearest_m < self.min_distance_m:
            self.min_distance_m = self.nearest_m
        return q

    def record(self, acting: bool, dt_s: float) -> None:
        """Book one step: whether the bound acted."""
        if acting:
            self.time_at_limit_s += dt_s
            if not self.acting:
                self.interventions += 1
        self.acting = acting

    def summary(self) -> dict[str, object]:
        return {"enabled": self.cfg.enabled, "distance_m": self.cfg.distance_m,
                "delay_s": self.cfg.delay_s, "bins": self.cfg.bins,
                "map_source": self.points_r is not None,
                "workspace_obstacles": len(self.workspace.obstacles),
                "points": len(self.points_v),
                "time_at_limit_s": round(self.time_at_limit_s, 4),
                "interventions": self.interventions,
                "min_obstacle_distance_m": (None if self.min_distance_m is None
                                            else round(self.min_distance_m, 4))}
