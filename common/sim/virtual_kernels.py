"""Compiled kernels of the virtual drone: envelope governor, stick PID, box (3.9), RK4.

One step of :meth:`master.virtual_drone.VirtualDrone.step`, re-stated on arrays for N
vehicles at once (:class:`common.sim.virtual_batch.VirtualDroneBatch`, the offline
sweep of design §8):

1. the envelope governor — :func:`common.control.envelope_governor.govern` itself,
   compiled here (one implementation of the governor for both drones);
2. the stick PID (3.5)–(3.8) of :meth:`common.control.virtual_pid.VirtualPID.wrench`,
   operation by operation (derivative on measurement with the turning yaw frame,
   conditional anti-windup, torque clamps);
3. ground contact (resting on the floor with less thrust than the weight: level, still,
   integrators reset), else RK4 of (2.60)–(2.62) in V with the wrench held
   (:func:`common.sim.kernels.rk4_quat_step`), then the box (3.9) as
   :meth:`common.control.workspace.Workspace.clamp_state`;
4. bookkeeping: time at each limit (in flight), hard-clamp firings on the walls and
   the ceiling, the largest horizontal speed.

tests/sim/test_virtual_batch.py checks the batch against the pure-Python VirtualDrone
over seconds of slammed sticks (walls, landing, take-off). ``QUADTELE_NO_NUMBA=1``
leaves every function here plain Python (the ``_jit`` of :mod:`common.sim.kernels`).

Parameter vectors: ``G`` of :func:`~common.control.envelope_governor.pack_governor`
(as a float64 array) and ``K`` (layout ``K_*`` below, :func:`pack_virtual`) for the PID,
the weight and the box.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.control import envelope_governor as _eg
from common.control import workspace as _ws
from common.control.envelope_governor import LIMITS, NO_POINTS, Z_SIZE
from common.control.virtual_pid import VirtualPIDGains
from common.control.workspace import FACES_WALLS, Workspace
from common.maths.quaternion import Array
from common.sim.kernels import HAVE_NUMBA, _jit, _numba, qmul4, rk4_quat_step
from common.sim.numba_cache import drop_stale_cache

# -- layout of K ----------------------------------------------------------------------
K_KP0, K_KP1, K_KD0, K_KD1, K_KI0, K_KI1, K_KWP, K_KWI, K_ILIM = range(9)
K_TL0, K_TL1, K_TL2, K_WEIGHT, K_FLOOR, K_HOVER, K_AUTH, K_COS_COMP, K_T_PID = range(9, 18)
K_LO, K_HI = 18, 21  # box (3.9) lo (3), hi (3)
K_SIZE = 24

N_LIMITS = len(LIMITS)
#: per-vehicle statistics: hard-clamp firings (walls, ceiling), largest |v_xy|
S_BOX_CLAMPS, S_MAX_SPEED_XY = 0, 1
S_SIZE = 2
#: per-vehicle outputs of the last step: T, φ_d, θ_d, ω_d, limit flags
O_T, O_PHI, O_THETA, O_W, O_FLAGS = range(5)
O_SIZE = 5



def _jit_calling(fn: Callable[..., Any], **callees: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled, its calls to the module-level functions named in ``callees``
    going to the compiled ones given (numba calls only compiled functions, and looks a
    callee up in the caller's module globals: here a copy of them)."""
    if not HAVE_NUMBA:
        return fn
    scope = {**fn.__globals__, **callees}
    return _jit()(types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__,
                                     fn.__closure__))


#: :func:`common.control.workspace.clamp_axis`, compiled.
clamp_axis = _jit()(_ws.clamp_axis)
_wall_bound = _jit_calling(_eg.wall_bound, braking_curve=_jit()(_eg.braking_curve))
_clamp_between_walls = _jit_calling(_eg.clamp_between_walls, wall_bound=_wall_bound)
#: :func:`common.control.envelope_governor.govern`, compiled with the helpers it calls.
_obstacle_cap = _jit_calling(_eg.obstacle_cap, wall_bound=_wall_bound)
govern = _jit_calling(_eg.govern, wall_bound=_wall_bound,
                      clamp_between_walls=_clamp_between_walls, obstacle_cap=_obstacle_cap)


def pack_virtual(gains: VirtualPIDGains, mass_kg: float, g: float, thrust_max_N: float,
                 workspace: Workspace) -> Array:
    """The flat vector ``K`` of the PID (3.5)–(3.8), the weight and the box."""
    K = np.zeros(K_SIZE)
    K[K_KP0], K[K_KP1] = gains.k_p
    K[K_KD0], K[K_KD1] = gains.k_d
    K[K_KI0], K[K_KI1] = gains.k_i
    K[K_KWP], K[K_KWI], K[K_ILIM] = gains.k_wp, gains.k_wi, gains.integral_limit
    K[K_TL0], K[K_TL1], K[K_TL2] = gains.torque_limit_Nm
    K[K_WEIGHT] = mass_kg * g
    K[K_FLOOR] = float(workspace.lo[1]) + 1e-6
    K[K_HOVER] = mass_kg * g
    K[K_AUTH] = gains.thrust_authority
    K[K_COS_COMP] = math.cos(gains.max_tilt_rad) if gains.tilt_compensation else -1.0
    K[K_T_PID] = thrust_max_N
    K[K_LO:K_LO + 3] = workspace.lo
    K[K_HI:K_HI + 3] = workspace.hi
    return K


@_jit()
def yaw_twist_y(q0: float, q2: float) -> tuple[float, float, float, float]:
    """q_vψ, the twist of q about y_v (3.1), as :func:`common.control.virtual_pid.yaw_twist`."""
    n = math.hypot(q0, q2)
    if n < 1e-9:
        return (1.0, 0.0, 0.0, 0.0)
    s = 1.0 if q0 >= 0 else -1.0
    return (s * q0 / n, 0.0, s * q2 / n, 0.0)


@_jit()
def pid_wrench(phi_d: float, theta_d: float, w_d: float, x: Array, integ: Array, K: Array,
               dt: float, integrate: bool) -> tuple[float, float, float]:
    """Body torque (τx, τy, τz) of (3.5)–(3.8) as VirtualPID.wrench; integrators in place."""
    # desired tilt (3.4)
    cp, sp = math.cos(phi_d / 2), math.sin(phi_d / 2)
    ct, st = math.cos(theta_d / 2), math.sin(theta_d / 2)
    d0, d1, d2, d3 = cp * ct, sp * ct, -sp * st, cp * st
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    # measured tilt q_vψ* ⊗ q_v, q0 ≥ 0
    w0, w1, w2, w3 = yaw_twist_y(q0, q2)
    m0, m1, m2, m3 = qmul4(w0, -w1, -w2, -w3, q0, q1, q2, q3)
    if m0 < 0:
        m0, m1, m2, m3 = -m0, -m1, -m2, -m3
    # error (3.5)
    e0, e1, e2, e3 = qmul4(d0, -d1, -d2, -d3, m0, m1, m2, m3)
    flipped = False
    if e0 < 0:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
        flipped = True
    wx, wy, wz = x[10], x[11], x[12]
    p0, _p1, p2, _p3 = qmul4(q0, q1, q2, q3, 0.0, wx, wy, wz)  # 2 q̇_v
    n2 = q0 * q0 + q2 * q2
    psi_dot = (q0 * p2 - q2 * p0) / n2 if n2 > 1e-12 else 0.0
    a0, a1, a2, a3 = qmul4(m0, m1, m2, m3, 0.0, wx, wy, wz)
    b0, b1, b2, b3 = qmul4(0.0, 0.0, psi_dot, 0.0, m0, m1, m2, m3)
    f0, f1, f2, f3 = qmul4(d0, -d1, -d2, -d3, a0 - b0, a1 - b1, a2 - b2, a3 - b3)
    if flipped:
        f0, f1, f2, f3 = -f0, -f1, -f2, -f3
    de1, de3 = 0.5 * f1, 0.5 * f3
    w_e = w_d - wy
    lim = K[K_ILIM]
    tl0, tl1, tl2 = K[K_TL0], K[K_TL1], K[K_TL2]
    pd_phi = K[K_KP0] * e1 + K[K_KD0] * de1
    pd_theta = K[K_KP1] * e3 + K[K_KD1] * de3
    pd_psi = K[K_KWP] * w_e
    if integrate:
        if abs(pd_phi + K[K_KI0] * integ[0]) < tl0:
            integ[0] = max(-lim, min(lim, integ[0] + e1 * dt))
        if abs(pd_theta + K[K_KI1] * integ[1]) < tl2:
            integ[1] = max(-lim, min(lim, integ[1] + e3 * dt))
        if abs(pd_psi + K[K_KWI] * integ[2]) < tl1:
            integ[2] = max(-lim, min(lim, integ[2] + w_e * dt))
    tau_phi = pd_phi + K[K_KI0] * integ[0]
    tau_theta = pd_theta + K[K_KI1] * integ[1]
    tau_psi = pd_psi + K[K_KWI] * integ[2]
    return (max(-tl0, min(tl0, tau_phi)), max(-tl1, min(tl1, tau_psi)),
            max(-tl2, min(tl2, tau_theta)))


@_jit()
def stick_thrust(stick: float, x: Array, K: Array) -> float:
    """VirtualPID.thrust_for: m g (1 + a·stick)/max(cos tilt, cos φ_max), in [0, T_max]."""
    if not math.isfinite(stick):
        stick = 0.0
    stick = -1.0 if stick < -1.0 else (1.0 if stick > 1.0 else stick)
    T = K[K_HOVER] * (1.0 + stick * K[K_AUTH])
    if K[K_COS_COMP] >= 0.0:
        T /= max(1.0 - 2.0 * (x[7] * x[7] + x[9] * x[9]), K[K_COS_COMP])
    return max(0.0, min(K[K_T_PID], T))


@_jit()
def virtual_step(x: Array, z: Array, integ: Array, sticks: Array, armed: bool, G: Array,
                 K: Array, P: Array, dt: float, work: Array, tal: Array, stats: Array,
                 out: Array) -> None:
    """One :meth:`VirtualDrone.step` of one vehicle, in place: state x (13,), governor
    state z (Z_SIZE,), PID integrators (3,), sticks (4,) roll, pitch, yaw, thrust;
    tal (N_LIMITS,) seconds at each limit, stats (S_SIZE,), out (O_SIZE,)."""
    grounded = x[1] <= K[K_FLOOR]
    flags = 0
    tx = ty = tz = 0.0
    if armed:
        phi, theta, wd, T, flags = govern(G, sticks[0], sticks[1], sticks[2], sticks[3], x,
                                          z, dt, NO_POINTS)
        tx, ty, tz = pid_wrench(phi, theta, wd, x, integ, K, dt, not grounded)
        out[O_PHI], out[O_THETA], out[O_W] = phi, theta, wd
    else:
        T = 0.0
        for i in range(z.shape[0]):
            z[i] = 0.0
    if grounded and T <= K[K_WEIGHT]:
        # ground contact: level, still, keeping the heading; integrators reset
        if armed:  # the jerk limit starts from 0 at take-off; idle rotors shown
            z[0] = max(z[0], 0.0)
            T = min(T, stick_thrust(sticks[3], x, K))
        y0, y1, y2, y3 = yaw_twist_y(x[6], x[8])
        x[3] = 0.0
        x[4] = 0.0
        x[5] = 0.0
        x[6], x[7], x[8], x[9] = y0, y1, y2, y3
        x[10] = 0.0
        x[11] = 0.0
        x[12] = 0.0
        integ[0] = 0.0
        integ[1] = 0.0
        integ[2] = 0.0
        out[O_T] = T
        out[O_FLAGS] = 0.0
        return
    out[O_T] = T
    out[O_FLAGS] = flags
    if flags != 0:
        for i in range(tal.shape[0]):
            if flags & (1 << i):
                tal[i] += dt
    rk4_quat_step(x, T, tx, ty, tz, dt, P, work, x)
    # box (3.9), the last resort (Workspace.clamp_state)
    faces = 0
    for i in range(3):
        faces |= clamp_axis(x, i, K[K_LO + i], K[K_HI + i])
    if faces & FACES_WALLS:
        stats[S_BOX_CLAMPS] += 1.0
    v = math.sqrt(x[3] * x[3] + x[5] * x[5])
    if v > stats[S_MAX_SPEED_XY]:
        stats[S_MAX_SPEED_XY] = v


@_jit()
def virtual_step_batch(X: Array, Z: Array, I: Array, U: Array, armed: NDArray[np.bool_], G: Array,
                       K: Array, P: Array, dt: float, n_steps: int, W: Array, TAL: Array,
                       S: Array, O: Array) -> None:
    """``n_steps`` steps of :func:`virtual_step` with the sticks held, N vehicles in
    series: X (N, 13), Z (N, Z_SIZE), I (N, 3), U (N, 4), armed (N,), W (N, 5, 13),
    TAL (N, N_LIMITS), S (N, S_SIZE), O (N, O_SIZE)."""
    for i in range(X.shape[0]):
        for _ in range(n_steps):
            virtual_step(X[i], Z[i], I[i], U[i], armed[i], G, K, P, dt, W[i], TAL[i], S[i],
                         O[i])


if HAVE_NUMBA:

    @_numba.njit(cache=True, error_model="numpy", parallel=True)
    def virtual_step_batch_parallel(X: Array, Z: Array, I: Array, U: Array,
                                    armed: NDArray[np.bool_], G: Array, K: Array, P: Array,
                                    dt: float,
                                    n_steps: int, W: Array, TAL: Array, S: Array,
                                    O: Array) -> None:
        """:func:`virtual_step_batch` with the vehicles spread over threads (prange)."""
        for i in _numba.prange(X.shape[0]):
            for _ in range(n_steps):
                virtual_step(X[i], Z[i], I[i], U[i], armed[i], G, K, P, dt, W[i], TAL[i],
                             S[i], O[i])

else:  # pragma: no cover - QUADTELE_NO_NUMBA=1
    # type: ignore: numba types the compiled one as a Dispatcher, this is the plain function
    virtual_step_batch_parallel = virtual_step_batch  # type: ignore[assignment]


def _drop_stale_cache() -> None:
    """Numba's on-disk cache of a function is keyed on its own file only: the kernels
    above inline :func:`govern` (common/control/envelope_governor.py), the box's
    :func:`clamp_axis` (common/control/workspace.py) and the RK4 of
    common/sim/kernels.py, so an edit there would leave a stale compiled step. A stamp
    of those sources next to the cache drops this module's cached kernels when they
    change (they are then compiled once more: :mod:`common.sim.numba_cache`)."""
    from common.control import envelope_governor, workspace
    from common.sim import kernels

    drop_stale_cache(virtual_step, "virtual_kernels", (envelope_governor, workspace, kernels))


if HAVE_NUMBA:
    _drop_stale_cache()


def empty_work(n: int) -> dict[str, Any]:
    """Zeroed per-vehicle arrays of the kernels for ``n`` vehicles."""
    return {"Z": np.zeros((n, Z_SIZE)), "I": np.zeros((n, 3)), "W": np.zeros((n, 5, 13)),
            "TAL": np.zeros((n, N_LIMITS)), "S": np.zeros((n, S_SIZE)),
            "O": np.zeros((n, O_SIZE))}
