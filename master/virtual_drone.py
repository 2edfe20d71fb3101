"""The virtual drone: quaternion model (2.60)–(2.62) in V (y up) + stick PID (3.5)–(3.8)
+ workspace box (3.9), inside the real vehicle's envelope. Pure simulation, no clock and
no I/O.

    m ξ̈_v = L_qv(T e_y) + m (0, −g, 0),   q̇_v = ½ q_v ⊗ (0, Ω),   J_v Ω̇ = τ − Ω × J_v Ω

J_v is the vehicle inertia expressed in the y-up body frame (``QuadParams.inertia_in("y")``).
One step: the envelope governor (:mod:`common.control.envelope_governor`, when an
:class:`~common.control.envelope.Envelope` is given) turns the sticks into feasible
desired angles and thrust — speed and acceleration limits, the tilt and thrust of the
real vehicle, braking for the walls of the box shrunk by its margin —, the PID computes
(T, τ), RK4 integrates over dt with the wrench held, q_v is renormalised, and the box
(3.9) clamps the position and zeroes the outward velocity. With the governor the clamp
of the walls and the ceiling is only a last resort (``box_clamps`` counts its firings;
it should stay 0); the floor is the ground: a drone resting on it with less thrust than
its weight stays level and still (ground contact), and a disarmed drone has no thrust
and no torque. Without an envelope the drone is the thesis's, sticks straight to the PID.

The RK4 step is :class:`common.sim.integrators.QuaternionStepper` on
:class:`common.models.quaternion_model.QuaternionModel` with up = 'y' (the compiled
kernel when numba is there, the numpy reference otherwise), and the box is
:meth:`common.control.workspace.Workspace.clamp_state`: one implementation of each
equation for both drones. :class:`common.sim.virtual_batch.VirtualDroneBatch` is the
same drone for N vehicles at once (checked against this one).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from common.control.envelope import Envelope
from common.control.envelope_governor import (
    F_OBSTACLE,
    LIMITS,
    EnvelopeGovernor,
    GovernorConfig,
)
from common.control.obstacle_avoidance import NO_POINTS, ObstacleAvoidance
from common.control.virtual_pid import Sticks, VirtualPID, tilt_of, yaw_twist
from common.control.workspace import FACES_WALLS, Workspace
from common.maths.frames import vector_v_to_r
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.quaternion_model import QuaternionModel
from common.models.rotors import Mixer
from common.models.state import OMEGA, POS, QUAT, VEL
from common.sim.integrators import QuaternionStepper


class VirtualDrone:
    """The virtual vehicle of the master: ``step(sticks, dt)`` at the simulation rate.

    With ``envelope`` the sticks go through the :class:`EnvelopeGovernor`; the time spent
    at each limit is kept in :attr:`time_at_limits_s` (keys
    :data:`common.control.envelope_governor.LIMITS`), the largest horizontal speed in
    :attr:`max_speed_xy_m_s` and the firings of the hard box clamp on the walls and the
    ceiling in :attr:`box_clamps`.
    """

    def __init__(self, params: QuadParams, pid: VirtualPID, workspace: Workspace,
                 initial_position: ArrayLike = (0.0, 0.0, 0.0), initial_yaw_rad: float = 0.0,
                 envelope: Envelope | None = None,
                 governor_config: GovernorConfig | None = None,
                 avoidance: ObstacleAvoidance | None = None) -> None:
        self.params = params
        self.model = QuaternionModel.from_params(params, up="y")
        self._stepper = QuaternionStepper(self.model)
        self._xa = np.empty(13)
        self.pid = pid
        self.workspace = workspace
        self.mixer = Mixer(params.rotors)
        self._floor_y = float(workspace.lo[1]) + 1e-6
        self._weight_N = params.mass_kg * params.g
        self.envelope = envelope
        #: the known obstacles braked for (common/control/obstacle_avoidance.py): only
        #: with an envelope (the governor is what brakes)
        self.avoidance = avoidance if envelope is not None else None
        av = self.avoidance
        self.governor = (None if envelope is None else
                         EnvelopeGovernor(envelope, workspace, pid.gains, pid.thrust_max_N,
                                          governor_config,
                                          **({} if av is None else
                                             {"obstacles": av.governor_terms()})))
        self._compiled_govern = None
        if self.governor is not None and av is not None:
            from common.sim.kernels import HAVE_NUMBA

            if HAVE_NUMBA:
                from common.sim.virtual_kernels import govern as compiled

                self._compiled_govern = compiled
            self._Gg = np.array(self.governor.params)
            self._xg = np.empty(13)
            self._zg = np.empty(len(self.governor.z))
        self.armed = False
        self.thrust_N = 0.0
        self.torque_Nm = (0.0, 0.0, 0.0)
        self.phi_d = self.theta_d = self.yaw_rate_d = 0.0
        #: the governor's active limits of the last step (bits F_* of envelope_governor)
        self.limits = 0
        self._limit_bits = tuple((1 << i, name) for i, name in enumerate(LIMITS))
        self.sticks = Sticks()
        self.t_s = 0.0
        self.reset(initial_position, initial_yaw_rad)

    # -- state -----------------------------------------------------------------------
    def reset(self, position: ArrayLike, yaw_rad: float = 0.0) -> None:
        """At rest at ``position`` (clipped into the box) with yaw ``yaw_rad``; the PID,
        the governor and the statistics (time at limits, clamps, top speed) cleared."""
        self.time_at_limits_s: dict[str, float] = dict.fromkeys(LIMITS, 0.0)
        self.max_speed_xy_m_s = 0.0
        self.box_clamps = 0
        p = np.clip(np.asarray(position, dtype=float), self.workspace.lo, self.workspace.hi)
        c, s = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        self.x: list[float] = [*map(float, p), 0.0, 0.0, 0.0, c, 0.0, s, 0.0, 0.0, 0.0, 0.0]
        self.pid.reset()
        if self.governor is not None:
            self.governor.reset()
        if self.avoidance is not None:
            self.avoidance.reset_stats()

    @property
    def state(self) -> Array:
        """The 13-vector ξ_v, ξ̇_v, q_v, Ω (a copy)."""
        return np.array(self.x)

    @property
    def position(self) -> Array:
        return np.array(self.x[POS])

    @property
    def velocity(self) -> Array:
        return np.array(self.x[VEL])

    @property
    def attitude(self) -> Array:
        return np.array(self.x[QUAT])

    @property
    def body_rate(self) -> Array:
        return np.array(self.x[OMEGA])

    @property
    def yaw_quaternion(self) -> Array:
        """q_vψ, the twist of q_v about y_v (3.1)."""
        return np.array(yaw_twist(self.x[QUAT]))

    @property
    def on_ground(self) -> bool:
        return self.x[1] <= self._floor_y

    def rotor_speeds(self) -> Array:
        """Rotor speeds a real quadrotor would need for the current wrench (display):
        the body torque is mapped to the real body axes with q_r←v and the mixing (2.59)
        inverted with per-motor limits."""
        if not self.armed:
            return np.zeros(4)
        tau_r = vector_v_to_r(np.array(self.torque_Nm))
        return self.mixer.speeds_of(self.mixer.forces_for(self.thrust_N, tau_r))

    # -- dynamics --------------------------------------------------------------------
    def step(self, sticks: Sticks, dt_s: float) -> None:
        """Advance by one simulation step ``dt_s`` with the sticks held."""
        self.sticks = sticks
        x = self.x
        q = (x[6], x[7], x[8], x[9])
        grounded = x[1] <= self._floor_y
        av = self.avoidance
        near = NO_POINTS
        if av is not None and av.enabled:
            p = (x[0], x[1], x[2])
            av.refresh(self.t_s, p)
            near = av.points(p)
        if self.armed:
            gov = self.governor
            if gov is None:
                phi, theta, wd = self.pid.desired_angles(sticks)
                T_gov, flags = None, 0
            else:
                phi, theta, wd, T_gov, flags = (gov(sticks, x, dt_s) if len(near) == 0
                                                else self._govern_near(sticks, x, dt_s, near))
            T, tx, ty, tz, _ = self.pid.wrench(phi, theta, wd, sticks.thrust, q,
                                               (x[10], x[11], x[12]), dt_s,
                                               integrate=not grounded, thrust_N=T_gov)
            self.phi_d, self.theta_d, self.yaw_rate_d = phi, theta, wd
        else:
            T, tx, ty, tz = 0.0, 0.0, 0.0, 0.0
            flags = 0
            if self.governor is not None:
                self.governor.reset()
        if grounded and T <= self._weight_N:
            # Ground contact: resting on the floor, level, keeping its heading.
            w = yaw_twist(q)
            x[3] = x[4] = x[5] = 0.0
            x[6], x[7], x[8], x[9] = w
            x[10] = x[11] = x[12] = 0.0
            self.pid.reset()
            if self.armed and self.governor is not None:
                # On the floor the drone's vertical acceleration is 0, whatever is asked
                # below the weight: the jerk limit starts from there at take-off, and the
                # rotors show the pilot's own (idle) thrust (nothing to limit here).
                z = self.governor.z
                z[0] = max(z[0], 0.0)
                T = min(T, self.pid.thrust_for(sticks.thrust, q))
            self.limits = 0
            if av is not None:
                av.record(False, dt_s)
            self.thrust_N, self.torque_Nm = T, (0.0, 0.0, 0.0)
            self.t_s += dt_s
            return
        self.limits = flags
        if av is not None:
            av.record(bool(flags & F_OBSTACLE), dt_s)
        if flags:  # time at each limit, in flight
            tal = self.time_at_limits_s
            for bit, name in self._limit_bits:
                if flags & bit:
                    tal[name] += dt_s
        self.thrust_N, self.torque_Nm = T, (tx, ty, tz)
        xa = self._xa
        xa[:] = x
        self._stepper.step(xa, T, (tx, ty, tz), dt_s, out=xa)
        x = xa.tolist()
        if self.workspace.clamp_state(x) & FACES_WALLS:  # box (3.9), the last resort
            self.box_clamps += 1
        self.x = x
        v = math.sqrt(x[3] * x[3] + x[5] * x[5])
        if v > self.max_speed_xy_m_s:
            self.max_speed_xy_m_s = v
        self.t_s += dt_s

    def _govern_near(self, sticks: Sticks, x: list[float], dt_s: float, q: Array
                     ) -> tuple[float, float, float, float, int]:
        """The governor with known obstacle points ``q`` near: the compiled
        :func:`~common.control.envelope_governor.govern` (the same function; its loop
        over up to 74 points costs ~0.1 ms a step in CPython) when numba is there."""
        gov = self.governor
        assert gov is not None
        if self._compiled_govern is None:
            return gov(sticks, x, dt_s, q)
        xa = self._xg
        xa[:] = x
        z = self._zg
        z[:] = gov.z
        out = self._compiled_govern(self._Gg, sticks.roll, sticks.pitch, sticks.yaw,
                                    sticks.thrust, xa, z, dt_s, q)
        gov.z[:] = z.tolist()
        return out

    def advance(self, sticks: Sticks, duration_s: float, dt_s: float) -> int:
        """``round(duration/dt)`` steps with the sticks held; returns the step count."""
        n = max(0, round(duration_s / dt_s))
        for _ in range(n):
            self.step(sticks, dt_s)
        return n

    def tilt_rad(self) -> float:
        """Angle between the body y axis and y_v."""
        t = tilt_of(self.x[QUAT])
        return 2.0 * math.acos(max(-1.0, min(1.0, t[0])))
