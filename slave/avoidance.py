"""Slave-side collision avoidance from the drone's own range sensor (docs/world.md).

In the spirit of PX4's CollisionPrevention, as a last barrier behind the slave's box
(design §8), independent of the master:

* **Bins.** Each completed scan is folded into ``n_bins`` horizontal sectors around the
  drone (72 of 5°, as MAVLink ``OBSTACLE_DISTANCE``): for each sector the nearest
  horizontal distance of a return within ``band_m`` of the drone's height z, where the
  drone was when the beam was cast. Free space is carved along each ray inside the band
  (OctoMap's idea): a beam cast from within the band whose return lies outside it, or
  that returned nothing, proves its sector free up to where it leaves the band, s_out =
  (±``band_m`` − (o_z − z))/d_z along the ray (o its origin, d its direction; never, for
  a level beam), and one without a return no farther than its range limit: that point's
  horizontal distance bounds the sector as a return would (a tilted drone's beams meet
  the floor or the ceiling beyond it; past it the band is unseen). A return on the
  room's floor or ceiling (within :data:`ROOM_TOLERANCE_M`), or one in the band but more
  than 45° below or above the drone (the vertical's, below), is no obstacle of its
  sector either: its beam proves the sector free up to the return, or to where it leaves
  the band if that comes first (as obstacles, the down cone's eight returns 45° apart on
  a top or the floor within ``band_m`` below would hold the drone where it is; a beam
  tilted low over the floor meets it inside the band). A level beam without a return
  marks its sector free up to its range limit; a sector no beam crossed inside the band
  has *no data*. A sector's distance is its nearest return in the band, within the
  farthest its beams proved free (a steep beam leaving the band early does not hide a
  level one's). The room's walls are obstacles here like any other: the box keeps the
  reference its margin (0.5 m) inside them, but a beginner's drone overshoots that
  margin, and the walls' braking is what kept it off them (the offline sweep with the
  walls' returns left out: 471 of 2000 flights touched a wall, against 3). The obstacle
  returns the vertical remembers (below) bound their sectors too, those within the band
  and within 45° of the horizontal (:func:`fold_remembered`): a level scan passes over a
  top just below the drone, which a tilted beam had shown. Between scans the distances
  follow the drone's own motion, d_i ← d_i − Δξ·u_i.
* **The vertical.** The returns of every beam (the up ranger, the down ranger and the
  cone around it, a scanner's beams when the drone tilts) of the scans of the last
  ``memory_s`` — all of them, the horizontal scan's too, as the drone moves through the
  room they paint the obstacles' sides at the heights it flew — that lie within ρ ≤ r +
  ``distance_m`` horizontally of the drone's vertical and farther below (above) its
  centre than ρ (the master's up and down bins: more than 45° from the horizontal) bound
  the motion down (up): d_down (d_up) the nearest such height difference, followed
  between scans by the drone's own vertical motion. Straight down, the sphere meets a
  point only within ρ < r of its vertical; such a point less than 45° below lies within
  √2 r of its centre, inside the safety distance already, where the sectors bound it
  (they take the returns within 45° of the horizontal): what the vertical needs is a
  return on every top that comes under the sphere, not only on the one under its centre
  — ``scan2d``'s down cone (common/world/sensor.py) sees the tops around the vertical.
  The room is not an obstacle: a return within :data:`ROOM_TOLERANCE_M` of the room's
  floor, ceiling or walls is the room's (an obstacle lower than that above the floor
  counts as floor: the box's floor margin is far above it); the box's floor and ceiling
  margins bound the vertical as before. Nothing seen below or above is no bound (the
  box's). The box wins: the bound never holds the reference above the box's top nor
  below its floor margin (held there, the drone would drift on into the ceiling or the
  floor with nothing pulling it back).
* **The returns between.** A remembered return more than ``band_m`` above or below the
  drone and outside the vertical's cone counts for neither; the nearest
  :data:`HOLE_POINTS` of them bound the horizontal reference as sectors of their own,
  each by the 3D distance and the vertical motion left (:func:`hole_bounds`): a fast
  diagonal descent onto the edge of a top ahead and below.
* **The limit** (PX4's ``CP_DIST``, ``CP_DELAY``). With u_i the unit vector of sector i
  (and of up, down) and g_i = d_i − r − ``distance_m`` the room left before the safety
  distance (r the airframe's radius), the reference is limited so that the drone stops
  at the safety distance: its lead over the drone toward each sector, (ξ_ref − ξ)·u_i,
  at most max(g_i − v_i τ, 0) with v_i = ξ̇·u_i and τ = ``delay_s``, and its speed
  toward the sector, ξ̇_ref·u_i, at most sqrt(2 a_b g_i + c²) − c (0 for g_i ≤ 0; a_b =
  ``brake_accel_m_s2``, c = a_b ``reaction_s``: the speed from which the drone still
  stops if it brakes only ``reaction_s`` later, :func:`approach_speed`). Only the
  components *toward* a sector are cut (all of them: what the sector-by-sector cuts
  leave is scaled down where they do not reach a reference within every bound,
  :func:`cut_toward`): the pilot slides along an obstacle and can always back away;
  nothing jumps where nothing is near (the reference passes as the same floats).
  Vertically the speed is sqrt(2 a_b max(g, 0)): the thrust brakes without turning
  the drone over first. Up and down, a reference whose lead was cut
  keeps no speed away from the obstacle: that is the pilot's reference, beyond the cut,
  coming back toward the drone, not a way out (kept, it lifted the drone, its reference
  held at its own height each tick, into the ceiling).
* **No data.** Like PX4 with ``CP_GO_NO_DATA = 0``: no motion into a sector without data
  (``go_no_data = true`` allows it, and then a beam leaving the band proves its sector
  free beyond too); data older than ``data_timeout_s`` is none (vertically: no bound).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from common.config import Section, param, read_config
from common.maths.quaternion import Array
from common.sim.kernels import _jit
from common.world.sensor import Scan
from slave.reference import RefR

#: Returns this close to the room's faces are the room's (floor, ceiling, walls), not an
#: obstacle's: 3σ of the noisiest preset's range noise (lidar16, 3 cm) and some.
ROOM_TOLERANCE_M = 0.1

AVOIDANCE_MODES = ("auto", "on", "off")
"""``[avoidance] enabled``: "auto" (the default) is on whenever the ``[sensor]`` is."""


@dataclass(frozen=True)
class AvoidanceConfig:
    """``[avoidance]``: the slave's own collision prevention (needs a ``[sensor]``)."""

    enabled: str = param("auto", choices=AVOIDANCE_MODES,
                         doc='"on": bound the references by the sensed obstacles (needs a '
                             '[sensor]); "auto": on whenever the sensor is; "off"')
    distance_m: float = param(0.5, gt=0, unit="m", doc="stop this far from an obstacle "
                                                      "(PX4 CP_DIST), surface to surface")
    delay_s: float = param(0.4, ge=0, unit="s", doc="sensor and tracking delay "
                                                   "(PX4 CP_DELAY)")
    brake_accel_m_s2: float = param(2.5, gt=0, doc="the braking toward an obstacle")
    reaction_s: float = param(0.2, ge=0, unit="s", doc="the drone brakes this late: the "
                                                      "speed allowed toward an obstacle "
                                                      "leaves room for it")
    bins: int = param(72, ge=4, le=360, doc="horizontal sectors (OBSTACLE_DISTANCE: 72)")
    band_m: float = param(0.5, gt=0, unit="m", doc="returns this close to the drone's "
                                                   "height count")
    go_no_data: bool = param(False, onoff=True, doc='"on": motion into a sector without '
                                                    'data is allowed (PX4 CP_GO_NO_DATA)')
    data_timeout_s: float = param(0.5, gt=0, unit="s", doc="older bins are no data")
    memory_s: float = param(1.0, ge=0, unit="s", doc="the returns of the scans this recent "
                                                     "bound the vertical")

    @classmethod
    def from_section(cls, sec: Section) -> AvoidanceConfig:
        return read_config(cls, sec)

    def resolved(self, sensor: bool) -> AvoidanceConfig:
        """This section with ``enabled = "auto"`` resolved: "on" with a sensor, "off"
        without; "on" and "off" as they are (world_parts refuses "on" without one)."""
        if self.enabled != "auto":
            return self
        return replace(self, enabled="on" if sensor else "off")


class ObstacleBins:
    """The nearest obstacle per horizontal sector, free space carved along the rays
    inside the band (module docstring)."""

    def __init__(self, n_bins: int, band_m: float, go_no_data: bool = False,
                 room_z: tuple[float, float] = (-math.inf, math.inf)) -> None:
        self.n = n_bins
        self.band_m = band_m
        self.go_no_data = go_no_data
        #: the room's floor and ceiling heights: their returns are no obstacles here
        self.room_z = (float(room_z[0]), float(room_z[1]))
        self._w = np.empty((2, n_bins))  # fold_scan's scratch
        a = (np.arange(n_bins) + 0.5) * 2 * math.pi / n_bins
        self.u = np.stack([np.cos(a), np.sin(a)], axis=1)
        self.d = np.full(n_bins, np.nan)  # NaN: no data
        self.t_s = -math.inf
        self.origin = np.zeros(2)  # where the distances are measured from

    def update(self, scan: Scan, t_s: float, position: Array,
               remembered: Array | None = None) -> None:
        """Fold a completed scan in (replacing the previous one); ``remembered``: the
        obstacle returns of the last scans (m, 3), those within the band and within 45°
        of the horizontal from ``position`` bounding their sectors too."""
        d = np.empty(self.n)
        limits = (np.full(len(scan.ranges_m), math.inf) if scan.limits_m is None
                  else np.ascontiguousarray(scan.limits_m, dtype=float))
        fold_scan(np.ascontiguousarray(scan.origins_r, dtype=float),
                  np.ascontiguousarray(scan.directions_r, dtype=float),
                  np.ascontiguousarray(scan.ranges_m, dtype=float), limits,
                  float(position[0]), float(position[1]), float(position[2]), self.n,
                  self.band_m, self.u, d, self.go_no_data, self._w,
                  self.room_z[0] + ROOM_TOLERANCE_M, self.room_z[1] - ROOM_TOLERANCE_M)
        if remembered is not None and len(remembered):
            fold_remembered(d, remembered, position, self.band_m, self.u)
        self.d = d
        self.t_s = t_s
        self.origin = np.asarray(position[:2], float).copy()

    def distances(self, t_s: float, position: Array, timeout_s: float) -> Array:
        """d_i from ``position`` (the drone's motion since the scan taken off), NaN where
        there is no data."""
        if t_s - self.t_s > timeout_s:
            return np.full(self.n, np.nan)
        shift = self.u @ (np.asarray(position[:2], float) - self.origin)
        return self.d - shift


@_jit()
def fold_scan(o: Array, d: Array, r: Array, lim: Array, px: float, py: float, pz: float,
              n_bins: int, band_m: float, u: Array, out: Array, go_no_data: bool, w: Array,
              floor_z: float, ceiling_z: float) -> None:
    """The fold of :meth:`ObstacleBins.update` (compiled; the sweep's kernel flies it
    too): the nearest horizontal distance per sector (NaN: no beam crossed the band in
    it, inf: free) of the scan (origins ``o``, directions ``d``, ranges ``r``) from
    (px, py, pz), free space carved along each ray inside the band (a beam without a
    return up to its range limit ``lim`` at most), into ``out``
    (n_bins,); ``w`` (2, n_bins) scratch: per sector the nearest return in the band and
    the farthest any beam proved free. A return at or below ``floor_z`` or at or above
    ``ceiling_z`` (the room's floor or ceiling), or one in the band more than 45° below
    or above (px, py, pz) (the vertical's), is no obstacle: its beam proves its sector
    free up to the return or to where it leaves the band, the nearer. A beam more than
    60° off the horizontal is not folded here."""
    for k in range(n_bins):
        out[k] = math.nan
        w[0, k] = math.inf
        w[1, k] = -math.inf
    two_pi = 2.0 * math.pi
    for i in range(r.shape[0]):
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        horiz = math.hypot(dx, dy)
        ri = r[i]
        if not (horiz > 0.5) or math.isnan(ri):
            continue
        hit = math.isfinite(ri)
        rr = ri if hit else 0.0
        z_hit = o[i, 2] + rr * dz
        # a return that is no obstacle of its sector: the room's floor or ceiling, or one
        # in the band but more than 45° below or above the drone (the vertical's)
        own = hit and not (floor_z < z_hit < ceiling_z)
        in_band = False
        if hit and not own and abs(z_hit - pz) <= band_m:
            steep = abs(z_hit - pz) > math.hypot(o[i, 0] + rr * dx - px,
                                                 o[i, 1] + rr * dy - py)
            in_band = not steep
            own = steep
        h0 = o[i, 2] - pz
        if dz > 0.0:
            s_out = (band_m - h0) / dz
        elif dz < 0.0:
            s_out = (-band_m - h0) / dz
        else:
            s_out = math.inf
        carved = (not in_band) and abs(h0) <= band_m
        if not (in_band or carved):
            continue
        if own:                          # free up to the return or the band's edge
            s_out = min(s_out, rr)
        elif not hit:                    # nothing seen: free up to its range limit
            s_out = min(s_out, lim[i])
        exits = math.isfinite(s_out)
        s = rr if in_band else (s_out if exits else 0.0)
        k = min(int((math.atan2(dy, dx) % two_pi) * n_bins / two_pi), n_bins - 1)
        if in_band or (exits and not go_no_data):
            h = max(horiz, 1e-9)
            rx = o[i, 0] + s * horiz * (dx / h) - px
            ry = o[i, 1] + s * horiz * (dy / h) - py
            dist = rx * u[k, 0] + ry * u[k, 1]
        else:
            dist = math.inf
        out[k] = 0.0                                   # covered
        if in_band and dist < w[0, k]:
            w[0, k] = dist
        if dist > w[1, k]:
            w[1, k] = dist
    for k in range(n_bins):
        if not math.isnan(out[k]):
            out[k] = min(w[0, k], w[1, k])


@_jit()
def fold_points(d: Array, points: Array, px: float, py: float, pz: float, band_m: float,
                u: Array) -> None:
    """:func:`fold_remembered`'s loop (compiled: the memory holds ~2700 returns with the
    default scanner, ~20 000 with ``lidar16``, folded at every scan inside the 500 Hz
    tick); rows with x NaN are skipped (the sweep's ring of scans)."""
    n = u.shape[0]
    two_pi = 2.0 * math.pi
    for i in range(points.shape[0]):
        qx = points[i, 0]
        if math.isnan(qx):
            continue
        dz = abs(points[i, 2] - pz)
        if not dz <= band_m:
            continue
        rx, ry = qx - px, points[i, 1] - py
        rho = math.hypot(rx, ry)
        if not (dz <= rho and rho > 0.0):
            continue
        k = min(int((math.atan2(ry, rx) % two_pi) * n / two_pi), n - 1)
        dist = rx * u[k, 0] + ry * u[k, 1]
        if dist < d[k]:  # False for NaN: no data stays none
            d[k] = dist


def fold_remembered(d: Array, points: Array, position: Array, band_m: float, u: Array
                    ) -> None:
    """Bound the sectors ``d`` (in place; NaN, no data, stays) by remembered obstacle
    returns ``points`` (m, 3): those within ``band_m`` of the drone's height and within
    45° of the horizontal from ``position`` (the steeper ones are the vertical's), each
    in the sector of its azimuth from the drone, at its horizontal distance along the
    sector's direction. A 2D scanner's level beams pass over an obstacle's top just below
    the drone; the returns that showed it (a tilted beam, a ranger, the sides painted
    lower down) keep bounding the way over it for ``memory_s``, as ArduPilot's
    proximity boundary keeps its layers."""
    fold_points(d, np.ascontiguousarray(points, dtype=float), float(position[0]),
                float(position[1]), float(position[2]), float(band_m),
                np.ascontiguousarray(u, dtype=float))


def warm_up() -> None:
    """Compile (or load from numba's cache) the folds before a loop needs them."""
    d, u = np.full(2, np.inf), np.array([[1.0, 0.0], [-1.0, 0.0]])
    fold_points(d, np.array([[1.0, 0.0, 0.0]]), 0.0, 0.0, 0.0, 0.5, u)
    vertical_extent(np.array([[1.0, 0.0, 0.0]]), 0.0, 0.0, 0.0, 0.76, math.inf, math.inf)
    gather_hole_points(np.array([[1.0, 0.0, 0.0]]), 0.0, 0.0, 0.0, 0.5, 0.76, 2.5,
                       np.empty((2, 3)), np.empty(2), 0)
    fold_scan(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), np.array([1.0]),
              np.array([4.0]), 0.0, 0.0,
              0.0, 2, 0.5, u, d, False, np.empty((2, 2)), -math.inf, math.inf)


def obstacle_returns(scan: Scan, room_lo: ArrayLike, room_hi: ArrayLike) -> Array:
    """The scan's returns as points in R (m, 3) less those on the room's faces (within
    :data:`ROOM_TOLERANCE_M` of its floor, ceiling or walls: the room, not obstacles)."""
    p = scan.points_r()
    keep = np.all((p > np.asarray(room_lo) + ROOM_TOLERANCE_M)
                  & (p < np.asarray(room_hi) - ROOM_TOLERANCE_M), axis=1)
    return np.asarray(p[keep])


@_jit()
def vertical_extent(points: Array, px: float, py: float, pz: float, reach_m: float,
                    up: float, down: float) -> tuple[float, float]:
    """:meth:`VerticalGaps.update`'s loop (compiled: ~20 000 remembered returns with
    ``lidar16``, at every scan inside the 500 Hz tick): (d_up, d_down), the nearest
    height difference of the rows of ``points`` (m, 3; x NaN: skipped) within ρ ≤
    ``reach_m`` of the vertical through (px, py, pz) and farther than ρ above (below)
    it, or ``up`` (``down``) if nearer; inf: none."""
    for i in range(points.shape[0]):
        qx = points[i, 0]
        if math.isnan(qx):
            continue
        dx, dy = qx - px, points[i, 1] - py
        rho = math.sqrt(dx * dx + dy * dy)
        if not rho <= reach_m:
            continue
        dz = points[i, 2] - pz
        if dz > rho and dz < up:
            up = dz
        if -dz > rho and -dz < down:
            down = -dz
    return up, down


class VerticalGaps:
    """The nearest sensed obstacle straight above and below the drone (module
    docstring): from the obstacle returns of the scans of the last ``memory_s`` within
    ``reach_m`` (r + ``distance_m``) of the drone's vertical; and, from the same
    returns, the :func:`hole_points` that neither the vertical nor a sector counts
    (those more than ``band_m`` above or below; none with ``band_m`` inf)."""

    def __init__(self, reach_m: float, room_lo: ArrayLike, room_hi: ArrayLike,
                 memory_s: float, band_m: float = math.inf) -> None:
        self.reach_m = reach_m
        self.band_m = band_m
        self.holes: Array = np.zeros((0, 3))  # hole_points at the last update
        self.room_lo = np.asarray(room_lo, float)
        self.room_hi = np.asarray(room_hi, float)
        self.memory_s = memory_s
        self.memory: deque[tuple[float, Array]] = deque()  # (scan time, its points)
        self.points: Array = np.zeros((0, 3))  # all of them, at the last update
        self.up = math.inf
        self.down = math.inf
        self.t_s = -math.inf
        self.z0 = 0.0  # the height they are measured from

    def update(self, scan: Scan, t_s: float, position: Array) -> None:
        """Remember a completed scan's obstacle returns; the gaps from ``position``."""
        self.memory.append((t_s, obstacle_returns(scan, self.room_lo, self.room_hi)))
        while t_s - self.memory[0][0] > self.memory_s:
            self.memory.popleft()
        p = np.concatenate([pts for _, pts in self.memory])
        self.points = p
        self.up, self.down = vertical_extent(p, float(position[0]), float(position[1]),
                                             float(position[2]), self.reach_m, math.inf,
                                             math.inf)
        self.t_s = t_s
        self.z0 = float(position[2])
        self.holes = hole_points(p, position, self.band_m, self.reach_m)

    def holes_at(self, t_s: float, timeout_s: float) -> Array | None:
        """The hole points of the last update, None if they are older than
        ``timeout_s`` (as :meth:`distances`)."""
        return None if t_s - self.t_s > timeout_s else self.holes

    def distances(self, t_s: float, position: Array, timeout_s: float) -> tuple[float, float]:
        """(d_up, d_down) from ``position`` (inf: nothing seen, or data too old)."""
        if t_s - self.t_s > timeout_s:
            return math.inf, math.inf
        rise = float(position[2]) - self.z0
        return self.up - rise, self.down + rise


def cut_toward(w: Array, u: Array, allowed: Array, passes: int = 3) -> bool:
    """Cut the 2D vector ``w`` in place so that w·u_i ≤ allowed_i (every allowed_i ≥ 0),
    the worst sector first, a few passes (cutting one component can raise another), so
    that what is left of ``w`` slides along the obstacles; True if cut.

    Where the passes do not reach a feasible ``w`` (sectors blocked all around the
    drone, as between two obstacles or in a corner: each cut raises another sector's
    component, and the passes zigzag), what is left is scaled toward 0 until it is:
    w ← t w with t = min over the sectors it still exceeds of allowed_i / (w·u_i) < 1,
    which keeps the others (allowed_i ≥ 0: scaling toward 0 never raises w·u_i beyond
    it). Without it, a drone between a pillar and a wall kept up to 0.35 m of lead into
    the pillar inside the safety distance (the offline sweep's pillars at 250 ms, seed
    202)."""
    cut = False
    for _ in range(passes):
        over = u @ w - allowed
        k = int(np.argmax(over))
        if over[k] <= 1e-12:
            return cut
        w -= over[k] * u[k]
        cut = True
    into = u @ w
    left = into - allowed > 1e-12
    if left.any():
        w *= max(float(np.min(allowed[left] / into[left])), 0.0)
    return cut


def approach_speed(gap_m: Array, a_b: float, reaction_s: float) -> Array:
    """The fastest approach from which the drone, braking at ``a_b`` only after
    ``reaction_s``, stops within ``gap_m``: v τ + v²/(2 a_b) = g, so
    v = sqrt(2 a_b g + c²) − c with c = a_b τ (0 for g ≤ 0; τ = 0: sqrt(2 a_b g)).

    τ is the time the drone takes to turn its thrust from pushing toward an obstacle to
    braking: the attitude loop's reversal, not instantaneous. With sqrt(2 a_b g) alone,
    a beginner's drone that the reference let accelerate toward a pillar until the
    last moment kept going for that time and came within 0.15 m of it (the offline
    sweep's pillars at 250 ms: 19 of 300 flights within 0.25 m)."""
    c = a_b * reaction_s
    return np.sqrt(2.0 * a_b * np.maximum(gap_m, 0.0) + c * c) - c


def vertical_bound(gap_m: float, v_toward: float, cfg: AvoidanceConfig
                   ) -> tuple[float, float]:
    """(allowed lead, allowed speed) toward an obstacle ``gap_m`` beyond the safety
    distance approached at ``v_toward``: max(g − v τ, 0) and sqrt(2 a_b max(g, 0))."""
    return (max(gap_m - max(v_toward, 0.0) * cfg.delay_s, 0.0),
            math.sqrt(2.0 * cfg.brake_accel_m_s2 * max(gap_m, 0.0)))


#: The remembered returns that neither a sector (more than ``band_m`` above or below)
#: nor a vertical gap (outside its 45° cone within r + ``distance_m``) counts: the
#: nearest :data:`HOLE_POINTS` of them within :data:`HOLE_RANGE_M` beyond r +
#: ``distance_m`` bound the horizontal reference (:func:`hole_bounds`). Without them a
#: fast diagonal descent onto a top ahead and below went unseen by both bounds until
#: ~0.6 m from its edge (the offline sweep: one contact in 2000 flights, seeds 350 and
#: 494, each with a variant of the defaults).
HOLE_POINTS, HOLE_RANGE_M = 32, 2.5


@_jit()
def gather_hole_points(points: Array, px: float, py: float, pz: float, band_m: float,
                       reach_m: float, range_m: float, hp: Array, hd: Array, n: int) -> int:
    """:func:`hole_points`'s loop (compiled: ~20 000 remembered returns with ``lidar16``
    at every scan, inside the 500 Hz tick): the rows of ``points`` (m, 3; x NaN:
    skipped) that count from (px, py, pz) added to the ``n`` already in ``hp`` (n_max, 3;
    ``hd`` their distances), the nearest kept when it is full, in no order; the new
    count."""
    lim = reach_m + range_m
    jmax, dmax = -1, -1.0
    for k in range(n):
        if hd[k] > dmax:
            jmax, dmax = k, hd[k]
    for i in range(points.shape[0]):
        qx = points[i, 0]
        if math.isnan(qx):
            continue
        qy, qz = points[i, 1], points[i, 2]
        dz = abs(qz - pz)
        if not dz > band_m:
            continue
        dx, dy = qx - px, qy - py
        rho = math.sqrt(dx * dx + dy * dy)  # not math.hypot: 19 ns a call, 20 000 calls
        if rho <= reach_m and dz > rho:
            continue
        dd = math.sqrt(rho * rho + dz * dz)
        if not dd <= lim:
            continue
        if n < hp.shape[0]:
            hp[n, 0], hp[n, 1], hp[n, 2], hd[n] = qx, qy, qz, dd
            if dd > dmax:
                jmax, dmax = n, dd
            n += 1
        elif dd < dmax:
            hp[jmax, 0], hp[jmax, 1], hp[jmax, 2], hd[jmax] = qx, qy, qz, dd
            jmax, dmax = 0, hd[0]
            for k in range(1, n):
                if hd[k] > dmax:
                    jmax, dmax = k, hd[k]
    return n


def hole_points(points: Array, position: Array, band_m: float, reach_m: float,
                n_max: int = HOLE_POINTS, range_m: float = HOLE_RANGE_M) -> Array:
    """The returns of ``points`` (m, 3) that no sector and no vertical gap counts from
    ``position``: more than ``band_m`` above or below it, and not within the vertical's
    cone (within ``reach_m`` of its vertical and steeper than 45°); the ``n_max`` nearest
    within ``reach_m + range_m``, nearest first."""
    hp, hd = np.empty((n_max, 3)), np.empty(n_max)
    n = gather_hole_points(np.ascontiguousarray(points, dtype=float).reshape(-1, 3),
                           float(position[0]), float(position[1]), float(position[2]),
                           float(band_m), float(reach_m), float(range_m), hp, hd, 0)
    order = np.argsort(hd[:n], kind="stable")
    return np.asarray(hp[:n][order])


def hole_bounds(holes: Array, x: Array, lead_z: float, vel_z: float,
                cfg: AvoidanceConfig, radius_m: float) -> tuple[Array, Array, Array]:
    """The horizontal bounds that the :func:`hole_points` ``holes`` (n, 3) put on the
    reference of a drone at ``x`` whose vertical lead and speed are already ``lead_z``,
    ``vel_z`` (after the vertical's and the box's bounds): (h, lead_ok, speed_ok), h
    (n, 2) the unit horizontal directions toward the points, and the reference's lead
    and speed along each h_j at most lead_ok_j, speed_ok_j (all ≥ 0), to be cut with
    the sectors' (:func:`cut_toward`).

    Each point bounds the motion toward it in 3D as a sector does in the plane: with m =
    (m_h h, m_z) its unit direction from the drone's centre and g = |q − ξ| − r −
    ``distance_m``, the lead toward it m·(ξ_ref − ξ) ≤ max(g − (m·ξ̇)⁺ τ, 0) and the
    speed m·ξ̇_ref ≤ :func:`approach_speed` (g). Only the horizontal part is cut:
    h·w_h ≤ max(allowed − m_z w_z, 0)/m_h. A drone moving straight up or down never
    meets such a point (it lies outside the vertical's cone, more than r from the
    drone's vertical), so the vertical is left to the vertical's and the box's bounds:
    a cut that lifted the reference away from a point below and ahead held a drone
    braking at the box's ceiling against it (a first try, in 3D: 6 of 70 re-flown near
    misses hit the ceiling from below)."""
    delta = holes - np.asarray(x[0:3], float)[None, :]
    rho = np.hypot(delta[:, 0], delta[:, 1])
    dist = np.hypot(rho, delta[:, 2])
    h = delta[:, 0:2] / rho[:, None]
    m_h, m_z = rho / dist, delta[:, 2] / dist
    g = dist - radius_m - cfg.distance_m
    v_m = (delta @ np.asarray(x[3:6], float)) / dist
    lead_3d = np.maximum(g - np.maximum(v_m, 0.0) * cfg.delay_s, 0.0)
    speed_3d = approach_speed(g, cfg.brake_accel_m_s2, cfg.reaction_s)
    return (h, np.maximum(lead_3d - m_z * lead_z, 0.0) / m_h,
            np.maximum(speed_3d - m_z * vel_z, 0.0) / m_h)


def limit_reference(ref: RefR, x: Array, d: Array, u: Array, cfg: AvoidanceConfig,
                    radius_m: float, up_down: tuple[float, float] = (math.inf, math.inf),
                    box_z: tuple[float, float] = (-math.inf, math.inf),
                    holes: Array | None = None) -> tuple[RefR, bool]:
    """``ref`` bounded toward every sector and up and down (``up_down``: the distances
    (d_up, d_down) of :class:`VerticalGaps`) (module docstring); ``ref`` itself and
    False when nothing was near. ``box_z``: the heights (lo, hi) of the slave's box,
    which win over the vertical bound: it never holds the reference above the box's top
    nor below its floor. ``holes``: the :func:`hole_points` (n, 3), each bounding the
    horizontal lead and speed toward it (:func:`hole_bounds`) with the sectors."""
    gap = d - radius_m - cfg.distance_m
    if cfg.go_no_data:
        gap = np.where(np.isnan(gap), np.inf, gap)
    else:
        gap = np.where(np.isnan(gap), 0.0, gap)
    # the vertical: up (+z) and down (−z) alike
    lead_z = float(ref.xi[2]) - float(x[2])
    vel_z = float(ref.xi_dot[2])
    cut_z = False
    for sign, d_z, edge in ((1.0, up_down[0], box_z[0]), (-1.0, up_down[1], box_z[1])):
        if d_z == math.inf:
            continue
        lead_ok, speed_ok = vertical_bound(d_z - radius_m - cfg.distance_m,
                                           sign * float(x[5]), cfg)
        lead_ok = max(lead_ok, sign * (edge - float(x[2])))  # the box wins
        if sign * lead_z > lead_ok:
            lead_z, cut_z = sign * lead_ok, True
            if sign * vel_z < 0.0:  # the cut-off reference coming back, not a way out
                vel_z = 0.0
        if sign * vel_z > speed_ok:
            vel_z, cut_z = sign * speed_ok, True
    # the plane: the sectors, and the returns neither they nor the vertical count
    p, v = x[0:2], x[3:5]
    lead = np.asarray(ref.xi[0:2], float) - p
    vel = np.asarray(ref.xi_dot[0:2], float).copy()
    v_i = u @ v
    allowed_lead = np.maximum(gap - np.maximum(v_i, 0.0) * cfg.delay_s, 0.0)
    allowed_speed = approach_speed(gap, cfg.brake_accel_m_s2, cfg.reaction_s)
    if holes is not None and len(holes):
        h, lead_h, speed_h = hole_bounds(holes, x, lead_z, vel_z, cfg, radius_m)
        u = np.concatenate([u, h])
        allowed_lead = np.concatenate([allowed_lead, lead_h])
        allowed_speed = np.concatenate([allowed_speed, speed_h])
    cut_lead = cut_toward(lead, u, allowed_lead)
    cut_vel = cut_toward(vel, u, allowed_speed)
    if not (cut_lead or cut_vel or cut_z):
        return ref, False
    xi = np.array(ref.xi, float)
    xi_dot = np.array(ref.xi_dot, float)
    xi[0:2] = p + lead
    xi_dot[0:2] = vel
    if cut_z:
        xi[2] = float(x[2]) + lead_z
        xi_dot[2] = vel_z
    return RefR(xi, xi_dot, ref.q_psi), True


class Avoidance:
    """The slave's collision prevention: bins and vertical gaps from the sensor, the
    limit on the tick's reference, the time spent at the limit. ``room_lo``/``room_hi``:
    the room in R (its floor, ceiling and walls are not obstacles)."""

    def __init__(self, cfg: AvoidanceConfig, radius_m: float, room_lo: ArrayLike,
                 room_hi: ArrayLike) -> None:
        self.cfg = cfg
        self.radius_m = radius_m
        self.bins = ObstacleBins(cfg.bins, cfg.band_m, cfg.go_no_data,
                                 (float(np.asarray(room_lo)[2]), float(np.asarray(room_hi)[2])))
        warm_up()  # not at the first scan, inside the loop
        self.vertical = VerticalGaps(radius_m + cfg.distance_m, room_lo, room_hi,
                                     cfg.memory_s, cfg.band_m)
        self.time_at_limit_s = 0.0
        self.scans = 0

    def sensed(self, scan: Scan, t_s: float, x: Array) -> None:
        self.vertical.update(scan, t_s, x[0:3])
        self.bins.update(scan, t_s, x[0:3], self.vertical.points)
        self.scans += 1

    def limit(self, ref: RefR, x: Array, t_s: float, dt_s: float,
              box_z: tuple[float, float] = (-math.inf, math.inf)) -> RefR:
        """The tick's reference bounded (``box_z``: the heights of the box it was kept
        in, see :func:`limit_reference`)."""
        d = self.bins.distances(t_s, x[0:3], self.cfg.data_timeout_s)
        up_down = self.vertical.distances(t_s, x[0:3], self.cfg.data_timeout_s)
        out, changed = limit_reference(ref, x, d, self.bins.u, self.cfg, self.radius_m,
                                       up_down, box_z,
                                       self.vertical.holes_at(t_s, self.cfg.data_timeout_s))
        if changed:
            self.time_at_limit_s += dt_s
        return out

    def summary(self) -> dict[str, object]:
        return {"enabled": True, "distance_m": self.cfg.distance_m,
                "delay_s": self.cfg.delay_s, "bins": self.cfg.bins,
                "go_no_data": self.cfg.go_no_data, "scans_used": self.scans,
                "time_at_limit_s": round(self.time_at_limit_s, 4)}
