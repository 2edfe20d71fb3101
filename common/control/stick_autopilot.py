"""A stick-producing autopilot for the virtual drone, and smooth set-point paths.

The scripted pilots (the thesis's monitoring task: take off, fly a square, land; hold;
click-to-fly) must fly the virtual drone the way a human does, **with the sticks**, so
that everything downstream — the stick PID (3.5)–(3.8), the quaternion model, the
link, the slave — sees the same kind of input as with a joystick. This module turns a
position set-point into the four sticks of :class:`~common.control.virtual_pid.Sticks`:

1. Position/velocity loop (frame V, y up), with feed-forward of the path's velocity and
   acceleration:

       a = a_ref + K_p (ξ_ref − ξ_v) + K_d (ξ̇_ref − ξ̇_v),

   horizontal part bounded by ``max_accel_xz``, vertical part by ``max_accel_up/down``.
2. Desired force F = m (a + g e_y) expressed in the yaw frame of the vehicle,
   F_h = q_vψ* ⊗ F ⊗ q_vψ, then the tilt that points the body y axis along F. With
   q_d = q_vφ ⊗ q_vθ (3.4) the body y axis is (−sin θ, cos θ cos φ, cos θ sin φ), so

       θ_d = asin(−F_h,x / ‖F‖),   φ_d = atan2(F_h,z, F_h,y),

   the tilt being first limited to ``max_tilt_deg`` by shortening the horizontal force.
3. Sticks: roll = φ_d / φ_max, pitch = θ_d / θ_max (φ_max of the stick PID), yaw-rate
   stick from a P loop on the yaw error, thrust stick = the inverse of the PID's thrust
   map for T = ‖F‖ at the current attitude.

Pure logic, no clock: :meth:`StickAutopilot.sticks` maps (state, set-point) to sticks.
:class:`MinimumJerkPath` strings minimum-jerk segments between waypoints, which is what
a calm pilot flies (bell-shaped speed, bounded acceleration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from common.config import Section, param, read_config
from common.control.virtual_pid import Sticks, VirtualPID, yaw_angle
from common.maths.quaternion import Array
from common.models.state import POS, QUAT, VEL


@dataclass(frozen=True)
class Setpoint:
    """Where the autopilot should be: position, velocity, acceleration (V) and yaw ψ."""

    position: Array
    velocity: Array = field(default_factory=lambda: np.zeros(3))
    acceleration: Array = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0

    @classmethod
    def at(cls, position: ArrayLike, yaw_rad: float = 0.0) -> Setpoint:
        return cls(np.asarray(position, dtype=float), yaw_rad=yaw_rad)


@dataclass(frozen=True)
class AutopilotGains:
    """Gains of the position/velocity loop (units 1/s², 1/s) and its limits."""

    # ω_n = 1.5 rad/s horizontally (feed-forward does the rest), ζ = 1
    kp_xz: float = param(2.25, gt=0, unit="1/s²")
    kd_xz: float = param(3.0, ge=0, unit="1/s")
    kp_y: float = param(4.0, gt=0, unit="1/s²")   # ω_n = 2 rad/s vertically
    kd_y: float = param(4.0, ge=0, unit="1/s")
    max_accel_xz: float = param(3.0, gt=0, unit="m/s²")
    max_accel_up: float = param(3.0, gt=0, unit="m/s²")
    max_accel_down: float = param(3.0, gt=0, lt=9.8, unit="m/s²")
    max_tilt_rad: float = param(math.radians(25.0), key="max_tilt_deg", gt=0, le=60,
                                unit="deg")
    k_yaw: float = param(1.5, ge=0, unit="1/s", doc="yaw-rate command per rad of yaw error")

    @classmethod
    def from_section(cls, sec: Section) -> AutopilotGains:
        """``[pilot]`` keys kp_xz, kd_xz, kp_y, kd_y, max_accel_xz, max_accel_up,
        max_accel_down, max_tilt_deg (≤ 60), k_yaw."""
        return read_config(cls, sec)


def wrap_pi(a: float) -> float:
    """Angle in (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


@dataclass(frozen=True)
class StickAutopilot:
    """Position set-point → sticks, for a virtual drone flown by ``pid``."""

    gains: AutopilotGains
    pid: VirtualPID

    def desired_force(self, x: ArrayLike, sp: Setpoint) -> Array:
        """F = m (a + g e_y) of step 1, in V, with the acceleration limits applied."""
        x = np.asarray(x, dtype=float)
        gn = self.gains
        e_p = sp.position - x[POS]
        e_v = sp.velocity - x[VEL]
        a = np.array(sp.acceleration, dtype=float, copy=True)
        a[0] += gn.kp_xz * e_p[0] + gn.kd_xz * e_v[0]
        a[2] += gn.kp_xz * e_p[2] + gn.kd_xz * e_v[2]
        a[1] += gn.kp_y * e_p[1] + gn.kd_y * e_v[1]
        h = math.hypot(a[0], a[2])
        if h > gn.max_accel_xz:
            a[0] *= gn.max_accel_xz / h
            a[2] *= gn.max_accel_xz / h
        a[1] = min(gn.max_accel_up, max(-gn.max_accel_down, a[1]))
        m, g = self.pid.mass_kg, self.pid.g
        return np.array([m * a[0], m * (a[1] + g), m * a[2]])

    def sticks(self, x: ArrayLike, sp: Setpoint) -> Sticks:
        """The sticks that fly the drone in state ``x`` (13-vector, V) toward ``sp``."""
        x = np.asarray(x, dtype=float)
        q = x[QUAT]
        F = self.desired_force(x, sp)
        psi = yaw_angle(q)
        c, s = math.cos(psi), math.sin(psi)
        # F_h = R_y(ψ)ᵀ F: the force in the yaw frame (q_vψ* ⊗ F ⊗ q_vψ)
        fx, fy, fz = c * F[0] - s * F[2], F[1], s * F[0] + c * F[2]
        # tilt limit: keep the vertical force, shorten the horizontal one
        fh = math.hypot(fx, fz)
        lim = min(self.gains.max_tilt_rad, self.pid.gains.max_tilt_rad)
        fh_max = max(fy, 0.0) * math.tan(lim)
        if fh > fh_max:
            k = fh_max / fh if fh > 0 else 0.0
            fx, fz = fx * k, fz * k
        T = math.sqrt(fx * fx + fy * fy + fz * fz)
        if T < 1e-9:
            theta = phi = 0.0
        else:
            theta = math.asin(max(-1.0, min(1.0, -fx / T)))
            phi = math.atan2(fz, fy) if fy > 0 else 0.0
        tilt_max = self.pid.gains.max_tilt_rad
        yaw_rate = self.gains.k_yaw * wrap_pi(sp.yaw_rad - psi)
        return Sticks(
            roll=phi / tilt_max,
            pitch=theta / tilt_max,
            yaw=max(-1.0, min(1.0, yaw_rate / self.pid.gains.max_yaw_rate_rad_s)),
            thrust=self.pid.stick_for_thrust(T, q),
        ).clipped()


# ---------------------------------------------------------------------------------------
# Paths
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """Minimum-jerk move from ``a`` to ``b`` over ``duration_s`` starting at ``t0_s``:
    ξ(s) = a + (b − a)(10 s³ − 15 s⁴ + 6 s⁵), s = (t − t0)/T. Peak speed 1.875 L/T,
    peak acceleration 5.77 L/T²."""

    a: Array
    b: Array
    t0_s: float
    duration_s: float
    yaw_rad: float = 0.0

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    def at(self, t: float) -> Setpoint:
        T = self.duration_s
        s = 0.0 if T <= 0 else min(1.0, max(0.0, (t - self.t0_s) / T))
        d = self.b - self.a
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        if T <= 0 or s in (0.0, 1.0):
            v = a = 0.0
        else:
            v = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
            a = (60 * s - 180 * s**2 + 120 * s**3) / (T * T)
        return Setpoint(self.a + p * d, v * d, a * d, self.yaw_rad)

    @staticmethod
    def duration_for(length_m: float, max_speed: float, max_accel: float) -> float:
        """Shortest T with peak speed ≤ max_speed and peak acceleration ≤ max_accel."""
        if length_m <= 0:
            return 0.0
        return max(1.875 * length_m / max_speed, math.sqrt(5.7735 * length_m / max_accel))


@dataclass(frozen=True)
class MinimumJerkPath:
    """Waypoints joined by minimum-jerk segments, with a dwell at each waypoint."""

    segments: tuple[Segment, ...]

    @classmethod
    def through(cls, waypoints: Sequence[ArrayLike], speeds: Sequence[float],
                max_accel: float, *, t0_s: float = 0.0, dwell_s: float = 0.0,
                yaw_rad: float = 0.0) -> MinimumJerkPath:
        """Segments waypoint[i] → waypoint[i+1] with peak speed ``speeds[i]``."""
        pts = [np.asarray(w, dtype=float) for w in waypoints]
        if len(pts) < 2 or len(speeds) != len(pts) - 1:
            raise ValueError("need ≥ 2 waypoints and one speed per segment")
        segs = []
        t = t0_s
        for a, b, v in zip(pts[:-1], pts[1:], speeds, strict=True):
            T = Segment.duration_for(float(np.linalg.norm(b - a)), v, max_accel)
            segs.append(Segment(a, b, t, T, yaw_rad))
            t += T + dwell_s
        return cls(tuple(segs))

    @property
    def end_s(self) -> float:
        return self.segments[-1].t1_s

    @property
    def length_m(self) -> float:
        return float(sum(np.linalg.norm(s.b - s.a) for s in self.segments))

    def points(self) -> Array:
        """The polyline of the waypoints, shape (N, 3)."""
        return np.array([self.segments[0].a, *(s.b for s in self.segments)])

    def at(self, t: float) -> Setpoint:
        for seg in self.segments:
            if t < seg.t1_s:
                return seg.at(t)
        return self.segments[-1].at(t)
