"""Slave-side collision avoidance from the drone's own range sensor (docs/world.md).

In the spirit of PX4's CollisionPrevention, as a last barrier behind the slave's box
(design §8), independent of the master:

* **Bins.** Each completed scan is folded into ``n_bins`` horizontal sectors around the
  drone (72 of 5°, as MAVLink ``OBSTACLE_DISTANCE``): for each sector the nearest
  horizontal distance of a return within ``band_m`` of the drone's height, where the
  drone was when the beam was cast. A beam that returned nothing within its range marks
  its sector free up to that range; a sector no beam covered has *no data*. Between
  scans the distances follow the drone's own motion, d_i ← d_i − Δξ·u_i.
* **The limit** (PX4's ``CP_DIST``, ``CP_DELAY``). With u_i the unit vector of sector i
  and g_i = d_i − r − ``distance_m`` the room left before the safety distance (r the
  airframe's radius), the reference is limited so that the drone stops at the safety
  distance: its lead over the drone toward each sector, (ξ_ref − ξ)·u_i, at most
  max(g_i − v_i τ, 0) with v_i = ξ̇·u_i and τ = ``delay_s``, and its speed toward the
  sector, ξ̇_ref·u_i, at most sqrt(2 a_b max(g_i, 0)) (a_b = ``brake_accel_m_s2``).
  Only the components *toward* a sector are cut: the pilot slides along an obstacle and
  can always back away; nothing jumps where nothing is near (the reference passes as
  the same floats).
* **No data.** Like PX4 with ``CP_GO_NO_DATA = 0``: no motion into a sector without
  data (``go_no_data = true`` allows it); data older than ``data_timeout_s`` is none.

The vertical is left to the box's floor and ceiling margins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.config import Section, param, read_config
from common.maths.quaternion import Array
from common.world.sensor import Scan
from slave.reference import RefR


@dataclass(frozen=True)
class AvoidanceConfig:
    """``[avoidance]``: the slave's own collision prevention (needs a ``[sensor]``)."""

    enabled: bool = param(False, onoff=True, doc='"on": bound the references by the '
                                                 'sensed obstacles')
    distance_m: float = param(0.5, gt=0, unit="m", doc="stop this far from an obstacle "
                                                      "(PX4 CP_DIST), surface to surface")
    delay_s: float = param(0.4, ge=0, unit="s", doc="sensor and tracking delay "
                                                   "(PX4 CP_DELAY)")
    brake_accel_m_s2: float = param(2.5, gt=0, doc="the braking toward an obstacle")
    bins: int = param(72, ge=4, le=360, doc="horizontal sectors (OBSTACLE_DISTANCE: 72)")
    band_m: float = param(0.5, gt=0, unit="m", doc="returns this close to the drone's "
                                                   "height count")
    go_no_data: bool = param(False, onoff=True, doc='"on": motion into a sector without '
                                                    'data is allowed (PX4 CP_GO_NO_DATA)')
    data_timeout_s: float = param(0.5, gt=0, unit="s", doc="older bins are no data")

    @classmethod
    def from_section(cls, sec: Section) -> AvoidanceConfig:
        return read_config(cls, sec)


class ObstacleBins:
    """The nearest obstacle per horizontal sector (module docstring)."""

    def __init__(self, n_bins: int, band_m: float) -> None:
        self.n = n_bins
        self.band_m = band_m
        a = (np.arange(n_bins) + 0.5) * 2 * math.pi / n_bins
        self.u = np.stack([np.cos(a), np.sin(a)], axis=1)
        self.d = np.full(n_bins, np.nan)  # NaN: no data
        self.t_s = -math.inf
        self.origin = np.zeros(2)  # where the distances are measured from

    def update(self, scan: Scan, t_s: float, position: Array) -> None:
        """Fold a completed scan in (replacing the previous one)."""
        r = scan.ranges_m
        dirs = scan.directions_r
        horiz = np.hypot(dirs[:, 0], dirs[:, 1])
        ok = (horiz > 0.5) & ~np.isnan(r)  # beams within 60° of the horizontal
        hit = ok & np.isfinite(r)
        z = scan.origins_r[:, 2] + np.where(hit, r, 0.0) * dirs[:, 2]
        ok &= ~hit | (np.abs(z - position[2]) <= self.band_m)
        az = np.arctan2(dirs[:, 1], dirs[:, 0]) % (2 * math.pi)
        k = np.minimum((az * self.n / (2 * math.pi)).astype(int), self.n - 1)
        # a return's horizontal distance from the drone's position now
        pts = scan.origins_r[:, :2] + (np.where(hit, r, 0.0) * horiz)[:, None] * (
            dirs[:, :2] / np.maximum(horiz, 1e-9)[:, None])
        rel = pts - position[:2]
        dist = np.where(hit, np.einsum("ij,ij->i", rel, self.u[k]), np.inf)
        d = np.full(self.n, np.nan)
        for kk in np.unique(k[ok]):
            d[kk] = float(np.min(dist[ok & (k == kk)]))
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


def cut_toward(w: Array, u: Array, allowed: Array, passes: int = 3) -> bool:
    """Cut the 2D vector ``w`` in place so that w·u_i ≤ allowed_i, the worst sector
    first, a few passes (cutting one component can raise another); True if cut."""
    cut = False
    for _ in range(passes):
        over = u @ w - allowed
        k = int(np.argmax(over))
        if over[k] <= 1e-12:
            break
        w -= over[k] * u[k]
        cut = True
    return cut


def limit_reference(ref: RefR, x: Array, d: Array, u: Array, cfg: AvoidanceConfig,
                    radius_m: float) -> tuple[RefR, bool]:
    """``ref`` bounded toward every sector (module docstring); ``ref`` itself and False
    when nothing was near."""
    gap = d - radius_m - cfg.distance_m
    if cfg.go_no_data:
        gap = np.where(np.isnan(gap), np.inf, gap)
    else:
        gap = np.where(np.isnan(gap), 0.0, gap)
    p, v = x[0:2], x[3:5]
    lead = np.asarray(ref.xi[0:2], float) - p
    vel = np.asarray(ref.xi_dot[0:2], float).copy()
    v_i = u @ v
    allowed_lead = np.maximum(gap - np.maximum(v_i, 0.0) * cfg.delay_s, 0.0)
    allowed_speed = np.sqrt(2.0 * cfg.brake_accel_m_s2 * np.maximum(gap, 0.0))
    cut_lead = cut_toward(lead, u, allowed_lead)
    cut_vel = cut_toward(vel, u, allowed_speed)
    if not (cut_lead or cut_vel):
        return ref, False
    xi = np.array(ref.xi, float)
    xi_dot = np.array(ref.xi_dot, float)
    xi[0:2] = p + lead
    xi_dot[0:2] = vel
    return RefR(xi, xi_dot, ref.q_psi), True


class Avoidance:
    """The slave's collision prevention: bins from the sensor, the limit on the tick's
    reference, the time spent at the limit."""

    def __init__(self, cfg: AvoidanceConfig, radius_m: float) -> None:
        self.cfg = cfg
        self.radius_m = radius_m
        self.bins = ObstacleBins(cfg.bins, cfg.band_m)
        self.time_at_limit_s = 0.0
        self.scans = 0

    def sensed(self, scan: Scan, t_s: float, x: Array) -> None:
        self.bins.update(scan, t_s, x[0:3])
        self.scans += 1

    def limit(self, ref: RefR, x: Array, t_s: float, dt_s: float) -> RefR:
        d = self.bins.distances(t_s, x[0:3], self.cfg.data_timeout_s)
        out, changed = limit_reference(ref, x, d, self.bins.u, self.cfg, self.radius_m)
        if changed:
            self.time_at_limit_s += dt_s
        return out

    def summary(self) -> dict[str, object]:
        return {"enabled": True, "distance_m": self.cfg.distance_m,
                "delay_s": self.cfg.delay_s, "bins": self.cfg.bins,
                "go_no_data": self.cfg.go_no_data, "scans_used": self.scans,
                "time_at_limit_s": round(self.time_at_limit_s, 4)}
