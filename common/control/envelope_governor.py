"""Envelope governor of the virtual drone: the pilot's sticks → a feasible demand (design §8).

Between the pilot's sticks and the stick PID (3.5)–(3.8) of the virtual drone. The
sticks are read as an acceleration demand, the demand is bounded by the real vehicle's
envelope (:class:`common.control.envelope.Envelope`) and by the walls of the box (3.9),
and turned back into desired angles and a thrust for the PID:

1. **Sticks → demand.** With tilt compensation the thrust stick s_T is a vertical
   acceleration, a_v = g a s_T (T = m g (1 + a s_T)/cos tilt, a = ``thrust_authority``).
   The desired tilt (3.2)–(3.4) points the body up axis along
   b = (−sin θ_d, cos θ_d cos φ_d, cos θ_d sin φ_d) in the yaw frame, so at the vertical
   acceleration a_v the horizontal one is a_h = (g + a_v)(b_x/b_y, b_z/b_y)
   = (g + a_v)(−tan θ_d / cos φ_d, tan φ_d), rotated into V by the yaw ψ + ψ̇τ (6).
2. **Vertical limits** (the vertical part is decided first: the horizontal demand scales
   with g + a_v):

   * |a_v| ≤ a_z,max, then a jerk limit |ȧ_v| ≤ j_z on the *pilot's* demand (a slammed
     thrust stick ramps; the drone's acceleration never jumps);
   * speed: −k_z (v_down + v_y) ≤ a_v ≤ k_z (v_up − v_y) — a stick held against the
     limit settles the drone *at* the limit speed (the allowed acceleration goes to zero
     there, and is negative beyond it);
   * ceiling (box hi_y − margin): a wall, see 4;
   * floor (box lo_y, no margin): the drone may land. Its descent speed is bounded by
     the braking speed toward the floor plus a touchdown speed v_td, so it meets the
     floor at ≤ v_td (a landing, not a crash) and can rest there and take off again;
   * thrust: a_v ≤ T_usable cos(tilt)/m − g (the PID's tilt-compensated thrust stays
     within ``Envelope.thrust_usable_N``); finally a_v ≥ −a_z,max (g + a_v > 0: the
     thrust never has to point down).

3. **Horizontal limits**: |a_h| ≤ a_xy,max; speed: the component of a_h along the
   horizontal velocity ≤ k_s (v_xy,max − |v_h|) (the other component is free: the pilot
   can turn at the speed limit); walls per axis (4); then the physical limits: the tilt
   atan(|a_h|/(g + a_v)) ≤ θ_max and the thrust m ‖(a_h, g + a_v)‖ ≤ T_usable. The
   horizontal state in these bounds is the one predicted a lag ahead (6).
4. **Walls** (the box (3.9) shrunk by ``box_margin_m``; the floor as in 2). With d the
   distance to a wall and u the speed toward it, the virtual drone keeps
   u ≤ v_b(d), the braking curve

       v_b(d) = sqrt(2 a_b d + c²) − c  ≤  sqrt(2 a_b d) = Envelope.braking_speed(d),

   which is the braking speed of the envelope with the square root's infinite slope at
   the wall rounded off (slope a_b / c there: the last centimetres are approached
   exponentially, at rate a_b/c, instead of with a deceleration step). The bound is
   kept as a control barrier function (Ames et al., "Control barrier functions: theory
   and applications", ECC 2019): with h = v_b(d) − u ≥ 0, the acceleration toward the
   wall is limited so that ḣ ≥ −k_w h, i.e.

       a_toward ≤ k_w (v_b(d) − u) − v_b'(d) u,

   which is continuous in (d, u), equals −a_b u/(u + c) ≥ −a_b on the curve (braking,
   never harder than a_b), and is positive while the drone is slower than the curve. A
   drone beyond the wall (d < 0) is pushed back (v_b is odd in d). So a stick held toward
   a wall brings the drone to rest *at* the wall with a continuous deceleration; the hard
   clamp of (3.9) stays behind it as the last resort.
4c. **The slide** (known obstacles, :mod:`common.control.obstacle_avoidance`). A point
   above or below that caps (floors) the vertical demand takes b_j of it; the blocked
   part ±b_j ŷ has the tangential share b_j |m_y| m_h along the point's safety sphere
   (m the unit vector away from it, m_h its horizontal part), which breaks no bound of
   that point. The blocked part of the whole, |a_v − a_v,free|, is added to the
   horizontal demand along the b-weighted mean of those shares (times ``slide_gain``),
   before the horizontal limits of 3–4b, which bound it as any stick. So a descent
   beside a shelf's top edge slides off the edge instead of hovering above it with the
   sticks centred (a landing); at most half the blocked part (|m_y| m_h ≤ ½), zero for a
   point straight below or level, faded out linearly with the horizontal speed (none
   from :data:`SLIDE_SPEED_M_S` on), and continuous (→ 0 with the blocked part).
5. **Back to the PID.** If the horizontal demand was not changed the desired angles are
   the stick's, exactly; else the tilt that points the body up axis along
   F = m (a_h, g + a_v) (as :class:`common.control.stick_autopilot.StickAutopilot`):
   θ_d = asin(−F_x/‖F‖), φ_d = atan2(F_z, F_y) in the yaw frame. The thrust is the
   PID's stick thrust when the vertical demand was not changed, else
   T = m (g + a_v)/max(cos tilt, cos φ_max) (the same tilt compensation), at most
   T_usable. The yaw-rate stick passes through.

6. **The tilt loop's lag.** The horizontal acceleration follows the desired tilt
   through the attitude loop (3.6)–(3.7), whose mean delay is τ = k_d/k_p ≈ 0.17 s
   (:func:`attitude_lag_s`). Bounds computed on the present state would be met τ too
   late (measured: 13 % over the speed limit and 7 cm through a wall under slammed
   sticks). So (a) the horizontal position and velocity in 3–4 are those τ ahead,
   p + τ v + ½ τ² a_r and v + τ a_r, with a_r the acceleration of the present
   attitude and thrust; (b) the yaw frame of 1 and 5 is the one τ ahead, ψ + ψ̇τ: a
   demand fixed in V (a wall's) is realised by the lagging tilt loop rotated by ψ̇τ
   while the drone yaws, a stick's (fixed in the yaw frame) is not, and taking both
   in the frame ahead keeps the two conversions inverse to each other; (c) the
   remaining lag error a_r − a_h(previous step), low-passed (``lag_error_time_s``), is
   taken off each wall's bound where it points toward that wall. With these a slammed
   beginner stays within 1 mm of the walls and 2 % of the speed limit
   (tests/master/test_virtual_drone_envelope.py).

Every map above is continuous in the state and the sticks (clamps, projections and a
rate limit and a low-pass of continuous quantities), and when no bound is active the
sticks pass through unchanged. The horizontal speed projection has no direction at zero
speed; it is inactive there because k_s v_xy,max > a_xy,max (checked). The realised
horizontal acceleration may exceed a_xy,max for a moment when the thrust ramps up faster
than the tilt comes back (up to ≈ 5.4 m/s² measured; still below what the real vehicle
does at the tilt limit, g tan 35° = 6.9 m/s²).

One implementation for both drones: :func:`govern` is written on plain floats in the
subset numba compiles, so :class:`EnvelopeGovernor` calls it from CPython (the 1 kHz
loop of the master) and :mod:`common.sim.virtual_kernels` compiles the very same
function for the batched virtual drone. Its parameters travel as one flat tuple
(layout ``G_*``, :func:`pack_governor`), its state (jerk-limited a_v, low-passed lag
error, last horizontal demand) as one list of ``Z_SIZE`` floats updated in place.
Pure: no clock, no I/O (numpy only for the obstacle points' array).
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import Section, param, read_config
from common.control.envelope import Envelope
from common.control.virtual_pid import TILT_LIMIT_RAD, Sticks, VirtualPIDGains
from common.control.workspace import Workspace

#: The limits whose active time is recorded, in the order of the flag bits.
LIMITS: tuple[str, ...] = ("accel_xy", "speed_xy", "wall", "floor", "accel_z", "jerk_z",
                           "speed_z", "thrust", "tilt", "obstacle")
F_ACCEL_XY = 1 << 0   # |a_h| clamped to a_xy,max
F_SPEED_XY = 1 << 1   # horizontal speed limit
F_WALL = 1 << 2       # braking for a side wall or the ceiling
F_FLOOR = 1 << 3      # descent bounded by the floor's braking speed + touchdown speed
F_ACCEL_Z = 1 << 4    # |a_v| clamped to a_z,max
F_JERK_Z = 1 << 5     # the pilot's vertical demand ramped (jerk limit)
F_SPEED_Z = 1 << 6    # vertical speed limit
F_THRUST = 1 << 7     # total thrust at the usable limit
F_TILT = 1 << 8       # tilt at the envelope's limit
F_OBSTACLE = 1 << 9   # braking for a known obstacle (common/control/obstacle_avoidance.py)


@dataclass(frozen=True)
class GovernorConfig:
    """The governor's own tuning (keys of ``[envelope]``, all optional).

    Attributes
    ----------
    touchdown_speed_m_s
        v_td: the descent speed allowed at the floor (a firm but harmless landing; PX4's
        MPC_LAND_SPEED default is 0.7 m/s).
    jerk_max_z_m_s3
        j_z: the pilot's vertical acceleration demand ramps at this rate (0 → a_z,max in
        0.075 s at 40 m/s³, a few motor time constants), so a slammed thrust stick
        never makes the reference's acceleration jump.
    speed_gain_xy_1_s, speed_gain_z_1_s
        k_s, k_z: the speed limits' gains (allowed acceleration k (v_max − v)); time
        constants 1/k = 0.33 s and 0.25 s. The horizontal speed is taken one tilt-loop
        lag ahead (below), so the lag of the tilt does not overshoot the limit.
    wall_gain_1_s
        k_w of the walls' barrier ḣ ≥ −k_w h: the braking starts where the drone is
        (a_demand + braking)/k_w slower than the curve allows, i.e. early and gently.
    wall_blend_speed_m_s
        c of the braking curve v_b(d) = sqrt(2 a_b d + c²) − c: its slope at the wall is
        a_b / c (2.5 /s with the defaults). With the tilt loop's lag a stiffer wall
        (smaller c) overshoots it: c = 1 m/s keeps slammed sticks within 1 mm of the
        wall in the random-burst tests, c = 0.5 m/s let them through by up to 5 mm.
    lag_scale
        The prediction horizon τ as a multiple of the tilt loop's mean delay
        k_d/k_p (:func:`attitude_lag_s`, 0.167 s): the horizontal state and the yaw
        frame are taken τ ahead, where the tilt asked for now will have been reached.
    lag_error_time_s
        Time constant of the low-passed lag error (realised − asked horizontal
        acceleration); its part toward a wall is taken off that wall's bound, so a
        persistent error (e.g. a turning yaw frame) does not push the drone through.
    """

    touchdown_speed_m_s: float = param(0.3, ge=0)
    jerk_max_z_m_s3: float = param(40.0, gt=0)
    speed_gain_xy_1_s: float = param(3.0, gt=0)
    speed_gain_z_1_s: float = param(4.0, gt=0)
    wall_gain_1_s: float = param(5.0, gt=0)
    wall_blend_speed_m_s: float = param(1.0, gt=0)
    lag_scale: float = param(1.0, ge=0)
    lag_error_time_s: float = param(0.02, ge=0)

    def __post_init__(self) -> None:
        for name in ("jerk_max_z_m_s3", "speed_gain_xy_1_s", "speed_gain_z_1_s",
                     "wall_gain_1_s", "wall_blend_speed_m_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.touchdown_speed_m_s >= 0.0:
            raise ValueError(f"touchdown_speed_m_s must be >= 0, got "
                             f"{self.touchdown_speed_m_s}")

    @classmethod
    def from_section(cls, sec: Section) -> GovernorConfig:
        return read_config(cls, sec)


# -- flat parameter layout of govern() ------------------------------------------------
G_G, G_M, G_HOVER, G_AUTH, G_LIM, G_WMAX, G_COS_COMP, G_T_PID, G_T_USE = range(9)
G_TAN_TILT, G_A_XY, G_V_XY, G_A_Z, G_V_UP, G_V_DN, G_A_B, G_C, G_V_TD, G_J_Z = range(9, 19)
G_K_S, G_K_Z, G_K_W = range(19, 22)
G_X_LO, G_X_HI, G_Y_FLOOR, G_Y_CEIL, G_Z_LO, G_Z_HI, G_TU2, G_TAU, G_K_E = range(22, 31)
G_OB_DELAY, G_OB_FADE, G_OB_R, G_OB_C, G_OB_SLIDE = 31, 32, 33, 34, 35
"""Known obstacles: CP_DELAY-like τ_d, the h beyond which a point's bound fades out, the
radius R = r + d_safe of the drone's safety sphere, the braking curve's blend speed, the
gain of the slide (step 4c)."""
G_SIZE = 36
NO_POINTS = np.zeros((0, 3))
"""No known obstacle (:func:`govern`'s default)."""
#: the slide (step 4c) fades out linearly with the horizontal speed, gone at this: it
#: unsticks a blocked descent near rest (a landing beside an edge); at speed the pilot's
#: own motion carries the drone off the edge (in the offline sweep the slide at any
#: speed gave 2 collisions in 2000 flights, each fast past a low top the slave saw late)
SLIDE_SPEED_M_S = 0.5
#: the obstacles' bound gains this much (m/s² per m of h) beyond G_OB_FADE: it is gone
#: (inactive) a metre later, continuously
OB_FADE_GAIN = 20.0

# -- the governor's state (one vehicle): jerk-limited a_v, lag error, last demand in V
Z_A_F, Z_E_X, Z_E_Z, Z_A_X, Z_A_Z = range(5)
Z_SIZE = 5


@dataclass(frozen=True)
class Walls:
    """The walls the virtual drone brakes for: the box (3.9) shrunk by ``margin_m`` on
    the side walls and the ceiling; the floor is the box's own (the drone lands on it)."""

    x_lo: float
    x_hi: float
    y_floor: float
    y_ceiling: float
    z_lo: float
    z_hi: float

    @classmethod
    def of(cls, workspace: Workspace, margin_m: float) -> Walls:
        lo = [float(v) for v in workspace.lo]
        hi = [float(v) for v in workspace.hi]
        w = cls(lo[0] + margin_m, hi[0] - margin_m, lo[1], hi[1] - margin_m,
                lo[2] + margin_m, hi[2] - margin_m)
        if not (w.x_lo < w.x_hi and w.y_floor < w.y_ceiling and w.z_lo < w.z_hi):
            raise ValueError(
                f"box_margin_m {margin_m:g} leaves no room in the workspace box "
                f"lo={lo} hi={hi}: make the margin smaller or the box larger")
        return w

    def lo(self) -> tuple[float, float, float]:
        return (self.x_lo, self.y_floor, self.z_lo)

    def hi(self) -> tuple[float, float, float]:
        return (self.x_hi, self.y_ceiling, self.z_hi)


def pack_governor(envelope: Envelope, walls: Walls, gains: VirtualPIDGains,
                  thrust_max_N: float, config: GovernorConfig,
                  obstacles: tuple[float, float, float, float, float] = (
                      0.0, math.inf, 0.0, 1.0, 0.0),
                  ) -> tuple[float, ...]:
    """The flat parameter tuple of :func:`govern` (layout ``G_*``); checks that the
    pieces fit together. ``obstacles``: the known obstacles' τ_d (``CP_DELAY``), the h
    beyond which a point's bound fades out, the safety radius R, the braking curve's
    blend speed c and the slide's gain
    (:meth:`common.control.obstacle_avoidance.ObstacleAvoidance.governor_terms`)."""
    if not gains.tilt_compensation:
        raise ValueError("the envelope governor reads the thrust stick as a vertical "
                         "acceleration, which needs [virtual] tilt_compensation = true")
    m, g = envelope.mass_kg, envelope.g
    if not envelope.accel_max_z_m_s2 < g:
        raise ValueError(f"accel_max_z_m_s2 {envelope.accel_max_z_m_s2:g} must be below "
                         f"g = {g:g} (the thrust must keep pointing up)")
    if not config.speed_gain_xy_1_s * envelope.speed_max_xy_m_s > envelope.accel_max_xy_m_s2:
        raise ValueError("speed_gain_xy_1_s × speed_max_xy_m_s must exceed "
                         "accel_max_xy_m_s2 (the speed limit must be inactive at rest)")
    lim = min(gains.max_tilt_rad, TILT_LIMIT_RAD)
    G = [0.0] * G_SIZE
    G[G_G], G[G_M], G[G_HOVER] = g, m, m * g
    G[G_AUTH], G[G_LIM], G[G_WMAX] = gains.thrust_authority, lim, gains.max_yaw_rate_rad_s
    G[G_COS_COMP] = math.cos(gains.max_tilt_rad)
    G[G_T_PID], G[G_T_USE] = float(thrust_max_N), envelope.thrust_usable_N
    G[G_TAN_TILT] = math.tan(min(envelope.tilt_max_rad, lim))
    G[G_A_XY], G[G_V_XY] = envelope.accel_max_xy_m_s2, envelope.speed_max_xy_m_s
    G[G_A_Z], G[G_V_UP] = envelope.accel_max_z_m_s2, envelope.speed_max_up_m_s
    G[G_V_DN], G[G_A_B] = envelope.speed_max_down_m_s, envelope.brake_accel_m_s2
    G[G_C], G[G_V_TD] = config.wall_blend_speed_m_s, config.touchdown_speed_m_s
    G[G_J_Z] = config.jerk_max_z_m_s3
    G[G_K_S], G[G_K_Z], G[G_K_W] = (config.speed_gain_xy_1_s, config.speed_gain_z_1_s,
                                    config.wall_gain_1_s)
    G[G_X_LO], G[G_X_HI], G[G_Y_FLOOR] = walls.x_lo, walls.x_hi, walls.y_floor
    G[G_Y_CEIL], G[G_Z_LO], G[G_Z_HI] = walls.y_ceiling, walls.z_lo, walls.z_hi
    G[G_TU2] = (envelope.thrust_usable_N / m) ** 2
    G[G_TAU] = attitude_lag_s(gains) * config.lag_scale
    G[G_K_E] = 1.0 / config.lag_error_time_s if config.lag_error_time_s > 0 else 0.0
    G[G_OB_DELAY], G[G_OB_FADE], G[G_OB_R], G[G_OB_C], G[G_OB_SLIDE] = obstacles
    return tuple(G)


def attitude_lag_s(gains: VirtualPIDGains) -> float:
    """The mean delay of the tilt loop (3.6)–(3.7): J φ̈ = (k_p φ + k_d φ̇)/2 is
    ω_n²/(s² + 2ζω_n s + ω_n²) with mean delay 2ζ/ω_n = k_d/k_p (independent of J); the
    slower of roll and pitch (0.167 s with the default gains)."""
    return max(gains.k_d[0] / gains.k_p[0] if gains.k_p[0] else 0.0,
               gains.k_d[1] / gains.k_p[1] if gains.k_p[1] else 0.0)


def braking_curve(d: float, a_b: float, c: float) -> tuple[float, float]:
    """v_b(d) = sign(d)(sqrt(2 a_b |d| + c²) − c) and its slope a_b / sqrt(2 a_b |d| + c²)
    (step 4 of the module docstring)."""
    if d >= 0.0:
        r = math.sqrt(2.0 * a_b * d + c * c)
        return r - c, a_b / r
    r = math.sqrt(c * c - 2.0 * a_b * d)
    return c - r, a_b / r


def wall_bound(d: float, u: float, v_0: float, a_b: float, c: float, k_w: float) -> float:
    """The barrier's bound on the acceleration toward a wall (step 4 of the module
    docstring): a_toward ≤ k_w (v_b(d) + v_0 − u) − v_b'(d) u, with d the distance to
    the wall, u the speed toward it and v_0 the speed allowed at the wall (the floor's
    touchdown speed v_td; 0 for the side walls and the ceiling)."""
    vb, dvb = braking_curve(d, a_b, c)
    return k_w * (vb + v_0 - u) - dvb * u


def clamp_between_walls(a: float, d_hi: float, d_lo: float, u: float, e: float, a_b: float,
                        c: float, k_w: float) -> tuple[float, bool]:
    """The horizontal demand ``a`` along one axis of V bounded by its two walls (step 4,
    with the lag error of step 6 (c)): ``d_hi``, ``d_lo`` the distances to the wall on
    the + and the − side, ``u`` the velocity and ``e`` the lag error along the axis (the
    part of e toward a wall comes off that wall's bound). Returns the demand and
    whether a wall changed it."""
    hit = False
    cap = wall_bound(d_hi, u, 0.0, a_b, c, k_w) - max(e, 0.0)
    if a > cap:
        a = cap
        hit = True
    cap = wall_bound(d_lo, -u, 0.0, a_b, c, k_w) - max(-e, 0.0)
    if a < -cap:
        a = -cap
        hit = True
    return a, hit


def obstacle_cap(h: float, u: float, vt2_over_r: float, e_toward: float, delay_s: float,
                 fade_m: float, a_b: float, c: float, k_w: float) -> float:
    """The bound on the acceleration toward one known obstacle point (step 4b; the module
    docstring of :mod:`common.control.obstacle_avoidance`): the walls' barrier at the
    distance h less the ``CP_DELAY``-like τ_d max(u, 0), plus the centripetal v_t²/r of
    the motion past the point, the lag error toward it taken off, and beyond ``fade_m``
    raised by :data:`OB_FADE_GAIN` per metre (gone, continuously)."""
    cap = (wall_bound(h - delay_s * max(u, 0.0), u, 0.0, a_b, c, k_w) + vt2_over_r
           - max(e_toward, 0.0))
    if h > fade_m:
        cap += OB_FADE_GAIN * (h - fade_m)
    return cap


def govern(G: Sequence[float], roll: float, pitch: float, yaw: float, thrust: float,
           x: Sequence[float], z: MutableSequence[float], dt_s: float,
           Q: Any = NO_POINTS) -> tuple[float, float, float, float, int]:
    """One step of the governor (module docstring, steps 1–6).

    ``G`` from :func:`pack_governor`; the raw sticks (clipped here to [−1, 1], non-finite
    → 0, as :meth:`Sticks.clipped`); ``x`` the 13-state of the virtual drone (V, y up);
    ``z`` the governor's state (layout ``Z_*``), updated in place; ``Q`` the known
    obstacles' points in V, an (m, 3) array (the bins of
    :class:`common.control.obstacle_avoidance.ObstacleAvoidance`; none by default).
    Returns (φ_d, θ_d, ω_d, T, flags): desired angles and yaw rate, total thrust
    in N and the active limits as ``F_*`` bits.

    Written in the subset numba compiles (math only, calling only :func:`wall_bound`,
    :func:`clamp_between_walls` and :func:`obstacle_cap`): the batched virtual drone
    compiles this very function (:mod:`common.sim.virtual_kernels`).
    """
    # -- 1. sticks → demand (3.2)–(3.4), exactly as VirtualPID.desired_angles ----------
    if not math.isfinite(roll):
        roll = 0.0
    if not math.isfinite(pitch):
        pitch = 0.0
    if not math.isfinite(yaw):
        yaw = 0.0
    if not math.isfinite(thrust):
        thrust = 0.0
    roll = -1.0 if roll < -1.0 else (1.0 if roll > 1.0 else roll)
    pitch = -1.0 if pitch < -1.0 else (1.0 if pitch > 1.0 else pitch)
    yaw = -1.0 if yaw < -1.0 else (1.0 if yaw > 1.0 else yaw)
    thrust = -1.0 if thrust < -1.0 else (1.0 if thrust > 1.0 else thrust)
    lim = G[G_LIM]
    phi_s = max(-lim, min(lim, roll * lim))
    theta_s = max(-lim, min(lim, pitch * lim))
    w_d = yaw * G[G_WMAX]
    g = G[G_G]
    a_dem = g * G[G_AUTH] * thrust
    # measured attitude: tilt cosine (PID's tilt compensation) and yaw frame (cos ψ, sin ψ)
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    c_eff = max(1.0 - 2.0 * (q1 * q1 + q3 * q3), G[G_COS_COMP])
    n2 = q0 * q0 + q2 * q2
    tau = G[G_TAU]
    if n2 < 1e-18:
        cy, sy = 1.0, 0.0
    else:
        # the yaw frame one tilt-loop lag ahead, ψ + ψ̇τ (see the module docstring);
        # ψ̇ as in VirtualPID.wrench: 2 q̇ = q ⊗ (0, Ω), ψ̇ = (q0 2q̇2 − q2 2q̇0)/(q0² + q2²)
        wx, wy, wz = x[10], x[11], x[12]
        dl = tau * (q0 * (q0 * wy - q1 * wz + q3 * wx)
                    + q2 * (q1 * wx + q2 * wy + q3 * wz)) / n2
        c0, s0 = (q0 * q0 - q2 * q2) / n2, 2.0 * q0 * q2 / n2
        cl, sl = math.cos(dl), math.sin(dl)
        cy, sy = c0 * cl - s0 * sl, s0 * cl + c0 * sl
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    a_b, c, k_w = G[G_A_B], G[G_C], G[G_K_W]
    flags = 0

    # -- 2. vertical -------------------------------------------------------------------
    A_z = G[G_A_Z]
    a_f = z[Z_A_F]
    a_c = a_dem
    if a_c > A_z:
        a_c = A_z
        flags |= F_ACCEL_Z
    elif a_c < -A_z:
        a_c = -A_z
        flags |= F_ACCEL_Z
    step = G[G_J_Z] * dt_s
    if a_c > a_f + step:
        a_f = a_f + step
        flags |= F_JERK_Z
    elif a_c < a_f - step:
        a_f = a_f - step
        flags |= F_JERK_Z
    else:
        a_f = a_c
    z[Z_A_F] = a_f
    a_v = a_f
    k_z = G[G_K_Z]
    lo = -k_z * (G[G_V_DN] + vy)                       # descent speed
    if a_v < lo:
        a_v = lo
        flags |= F_SPEED_Z
    # floor: the descent speed −v_y ≤ v_b(d) + v_td
    lo = -wall_bound(py - G[G_Y_FLOOR], -vy, G[G_V_TD], a_b, c, k_w)
    if a_v < lo:
        a_v = lo
        flags |= F_FLOOR
    hi = k_z * (G[G_V_UP] - vy)                          # climb speed
    if a_v > hi:
        a_v = hi
        flags |= F_SPEED_Z
    hi = wall_bound(G[G_Y_CEIL] - py, vy, 0.0, a_b, c, k_w)   # ceiling: v_y ≤ v_b(d)
    if a_v > hi:
        a_v = hi
        flags |= F_WALL
    # known obstacles (step 4b), the vertical first: for a point above (below) its bound
    # caps (floors) a_v: all of it when it leaves room, its share m_y² when it brakes
    # (continuous at 0; a point level with the drone leaves a_v free)
    R_ob, c_ob, tau_d, fade = G[G_OB_R], G[G_OB_C], G[G_OB_DELAY], G[G_OB_FADE]
    n_q = Q.shape[0]
    # the slide (step 4c): each point's blocked part of the vertical demand, b_j ≥ 0,
    # and its weighted horizontal direction along the point's surface, Σ b_j |m_y| m_h
    a_v_free = a_v
    s_w, s_x, s_z = 0.0, 0.0, 0.0
    for j in range(n_q):
        dx, dy, dz = px - Q[j, 0], py - Q[j, 1], pz - Q[j, 2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        if r < 1e-9:
            continue
        my = dy / r                                      # the point below: > 0
        if my * my < 1e-12:
            continue
        mv = (dx * vx + dy * vy + dz * vz) / r
        cap = obstacle_cap(r - R_ob, -mv, (vx * vx + vy * vy + vz * vz - mv * mv) / r, 0.0,
                           tau_d, fade, a_b, c_ob, k_w)
        if cap < 0.0:
            cap *= my * my
        bound = -cap / my                                # a ceiling above, a floor below
        b = a_v_free - bound if my < 0.0 else bound - a_v_free
        if b > 0.0:
            s_w += b
            s_x += b * abs(my) * dx / r
            s_z += b * abs(my) * dz / r
        if my < 0.0 and a_v > bound:                     # point above: a ceiling
            a_v = bound
            flags |= F_OBSTACLE
        elif my > 0.0 and a_v < bound:                   # point below: a floor
            a_v = bound
            flags |= F_OBSTACLE
    # the part of the demand the points took, turned along their surfaces: the
    # tangential share of a blocked ±b ŷ is b |m_y| m_h (step 4c), faded out with the
    # horizontal speed (gone at SLIDE_SPEED_M_S: a blocked descent at rest, a landing)
    slide = 0.0
    if s_w > 0.0:
        fade_v = 1.0 - math.sqrt(vx * vx + vz * vz) / SLIDE_SPEED_M_S
        if fade_v > 0.0:
            slide = G[G_OB_SLIDE] * fade_v * abs(a_v - a_v_free) / s_w
    slide_x, slide_z = slide * s_x, slide * s_z
    hi = G[G_T_USE] * c_eff / G[G_M] - g                 # usable thrust
    if a_v > hi:
        a_v = hi
        flags |= F_THRUST
    if a_v < -A_z:                                       # thrust keeps pointing up
        a_v = -A_z
        flags |= F_ACCEL_Z
    f = g + a_v

    # -- 3. horizontal -----------------------------------------------------------------
    tx = -math.tan(theta_s) / math.cos(phi_s)            # b_x / b_y in the yaw frame
    tz = math.tan(phi_s)                                 # b_z / b_y
    ax = f * (cy * tx + sy * tz)                         # a_h in V = R_y(ψ) (yaw frame)
    az = f * (cy * tz - sy * tx)
    hmod = False                                         # horizontal demand changed
    if slide_x != 0.0 or slide_z != 0.0:
        ax += slide_x
        az += slide_z
        hmod = True
    n = math.sqrt(ax * ax + az * az)
    A_xy = G[G_A_XY]
    if n > A_xy:
        k = A_xy / n
        ax *= k
        az *= k
        flags |= F_ACCEL_XY
        hmod = True
    # the horizontal state one attitude lag ahead, with the acceleration the current
    # attitude gives (thrust m f / c_eff along the body up axis)
    ar = f / c_eff
    arx = ar * 2.0 * (q1 * q2 - q0 * q3)
    arz = ar * 2.0 * (q2 * q3 + q0 * q1)
    # lag error: realised minus what was asked for one step ago, low-passed; the part
    # toward a wall is taken off that wall's bound below (a disturbance observer)
    ke = min(dt_s * G[G_K_E], 1.0)
    ex = z[Z_E_X] + ke * (arx - z[Z_A_X] - z[Z_E_X])
    ez = z[Z_E_Z] + ke * (arz - z[Z_A_Z] - z[Z_E_Z])
    z[Z_E_X], z[Z_E_Z] = ex, ez
    hvx = vx + tau * arx
    hvz = vz + tau * arz
    hpx = px + tau * (vx + 0.5 * tau * arx)
    hpz = pz + tau * (vz + 0.5 * tau * arz)
    s = math.sqrt(hvx * hvx + hvz * hvz)
    if s > 1e-9:
        cap = G[G_K_S] * (G[G_V_XY] - s)
        au = (ax * hvx + az * hvz) / s
        if au > cap:
            k = (au - cap) / s
            ax -= k * hvx
            az -= k * hvz
            flags |= F_SPEED_XY
            hmod = True
    # -- 4. walls, per axis: a_toward ≤ k_w (v_b(d) − u) − v_b'(d) u ------------------
    ax, hit_x = clamp_between_walls(ax, G[G_X_HI] - hpx, hpx - G[G_X_LO], hvx, ex, a_b, c,
                                    k_w)
    az, hit_z = clamp_between_walls(az, G[G_Z_HI] - hpz, hpz - G[G_Z_LO], hvz, ez, a_b, c,
                                    k_w)
    if hit_x or hit_z:
        flags |= F_WALL
        hmod = True
    # -- 4b. known obstacles, per point: −m_h·a_h ≤ cap + m_y a_v, by projection -------
    for _ in range(2 if n_q > 0 else 0):
        for j in range(n_q):
            dx, dy, dz = hpx - Q[j, 0], py - Q[j, 1], hpz - Q[j, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            if r < 1e-9:
                continue
            mx, my, mz = dx / r, dy / r, dz / r          # away from the point
            mh2 = mx * mx + mz * mz
            if mh2 < 1e-9:
                continue
            mv = mx * hvx + my * vy + mz * hvz
            cap = obstacle_cap(r - R_ob, -mv,
                               (hvx * hvx + vy * vy + hvz * hvz - mv * mv) / r,
                               -(mx * ex + mz * ez), tau_d, fade, a_b, c_ob, k_w) + my * a_v
            over = -(mx * ax + mz * az) - cap
            if over > 1e-12:
                ax += over * mx / mh2
                az += over * mz / mh2
                flags |= F_OBSTACLE
                hmod = True
    # physical limits of the real vehicle: tilt, then the thrust's horizontal share
    n = math.sqrt(ax * ax + az * az)
    cap = f * G[G_TAN_TILT]
    if n > cap:
        k = cap / n
        ax *= k
        az *= k
        n = cap
        flags |= F_TILT
        hmod = True
    cap = math.sqrt(max(G[G_TU2] - f * f, 0.0))
    if n > cap:
        k = cap / n if n > 0.0 else 0.0
        ax *= k
        az *= k
        flags |= F_THRUST
        hmod = True

    z[Z_A_X], z[Z_A_Z] = ax, az

    # -- 5. back to desired angles and thrust ------------------------------------------
    if hmod:  # the horizontal demand was changed: the tilt of F = m (a_h, g + a_v)
        fx = cy * ax - sy * az                           # R_y(ψ)ᵀ: V → yaw frame
        fz = sy * ax + cy * az
        nf = math.sqrt(fx * fx + f * f + fz * fz)
        sn = -fx / nf
        theta = math.asin(-1.0 if sn < -1.0 else (1.0 if sn > 1.0 else sn))
        phi = math.atan2(fz, f)
    else:
        phi, theta = phi_s, theta_s
    if a_v == a_dem:  # unchanged: the PID's own stick thrust (VirtualPID.thrust_for)
        T = G[G_HOVER] * (1.0 + thrust * G[G_AUTH]) / c_eff
        T = max(0.0, min(G[G_T_PID], T))
    else:
        T = G[G_M] * f / c_eff
        T = max(0.0, min(min(G[G_T_PID], G[G_T_USE]), T))
    return phi, theta, w_d, T, flags


class EnvelopeGovernor:
    """:func:`govern` with its state (the jerk-limited vertical demand) for one vehicle.

    ``EnvelopeGovernor(envelope, workspace, gains, thrust_max_N)``; :meth:`__call__`
    takes the sticks and the 13-state and returns (φ_d, θ_d, ω_d, T, flags).
    """

    def __init__(self, envelope: Envelope, workspace: Workspace, gains: VirtualPIDGains,
                 thrust_max_N: float = math.inf,
                 config: GovernorConfig | None = None,
                 obstacles: tuple[float, float, float, float, float] = (
                     0.0, math.inf, 0.0, 1.0, 0.0),
                 ) -> None:
        self.envelope = envelope
        self.config = config or GovernorConfig()
        self.walls = Walls.of(workspace, envelope.box_margin_m)
        self.params = pack_governor(envelope, self.walls, gains, thrust_max_N, self.config,
                                    obstacles)
        self.z = [0.0] * Z_SIZE

    def reset(self) -> None:
        """Forget the governor's state (disarmed, or a new flight)."""
        z = self.z
        z[0] = z[1] = z[2] = z[3] = z[4] = 0.0

    def __call__(self, sticks: Sticks, x: Sequence[float], dt_s: float,
                 points: Any = NO_POINTS) -> tuple[float, float, float, float, int]:
        """One step; ``points`` the known obstacles' points in V ((m, 3), none by
        default)."""
        return govern(self.params, sticks.roll, sticks.pitch, sticks.yaw, sticks.thrust, x,
                      self.z, dt_s, points)


def active_limits(flags: int) -> list[str]:
    """The names (:data:`LIMITS`) of the bits set in ``flags``."""
    return [name for i, name in enumerate(LIMITS) if flags >> i & 1]
