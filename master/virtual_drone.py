"""The virtual drone: quaternion model (2.60)–(2.62) in V (y up) + stick PID (3.5)–(3.8)
+ workspace box (3.9). Pure simulation, no clock and no I/O.

    m ξ̈_v = L_qv(T e_y) + m (0, −g, 0),   q̇_v = ½ q_v ⊗ (0, Ω),   J_v Ω̇ = τ − Ω × J_v Ω

J_v is the vehicle inertia expressed in the y-up body frame (``QuadParams.inertia_in("y")``).
One step: the PID computes (T, τ) from the sticks, RK4 integrates over dt with the wrench
held, q_v is renormalised, and the box (3.9) clamps the position and zeroes the outward
velocity. The floor of the box is the ground: a drone resting on it with less thrust
than its weight stays level and still (ground contact), and a disarmed drone has no
thrust and no torque.

The RK4 step is :class:`common.sim.integrators.QuaternionStepper` on
:class:`common.models.quaternion_model.QuaternionModel` with up = 'y' (the compiled
kernel when numba is there, the numpy reference otherwise), and the box is
:meth:`common.control.workspace.Workspace.clamp`: one implementation of each equation
for both drones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.control.virtual_pid import Sticks, VirtualPID, tilt_of, yaw_twist
from common.control.workspace import Workspace
from common.maths.frames import vector_v_to_r
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.quaternion_model import QuaternionModel
from common.models.rotors import Mixer
from common.sim.integrators import QuaternionStepper


@dataclass(frozen=True)
class DroneConfig:
    """``[virtual]`` simulation settings."""

    sim_rate_hz: float = 1000.0
    initial_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_yaw_rad: float = 0.0


class VirtualDrone:
    """The virtual vehicle of the master: ``step(sticks, dt)`` at the simulation rate."""

    def __init__(self, params: QuadParams, pid: VirtualPID, workspace: Workspace,
                 initial_position: ArrayLike = (0.0, 0.0, 0.0), initial_yaw_rad: float = 0.0
                 ) -> None:
        self.params = params
        self.model = QuaternionModel.from_params(params, up="y")
        self._stepper = QuaternionStepper(self.model)
        self._xa = np.empty(13)
        self.pid = pid
        self.workspace = workspace
        self.mixer = Mixer(params.rotors)
        self._lo = [float(v) for v in workspace.lo]
        self._hi = [float(v) for v in workspace.hi]
        self.armed = False
        self.thrust_N = 0.0
        self.torque_Nm = (0.0, 0.0, 0.0)
        self.phi_d = self.theta_d = self.yaw_rate_d = 0.0
        self.sticks = Sticks()
        self.t_s = 0.0
        self.reset(initial_position, initial_yaw_rad)

    # -- state -----------------------------------------------------------------------
    def reset(self, position: ArrayLike, yaw_rad: float = 0.0) -> None:
        p = np.clip(np.asarray(position, dtype=float), self.workspace.lo, self.workspace.hi)
        c, s = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        self.x: list[float] = [*map(float, p), 0.0, 0.0, 0.0, c, 0.0, s, 0.0, 0.0, 0.0, 0.0]
        self.pid.reset()

    @property
    def state(self) -> Array:
        """The 13-vector ξ_v, ξ̇_v, q_v, Ω (a copy)."""
        return np.array(self.x)

    @property
    def position(self) -> Array:
        return np.array(self.x[0:3])

    @property
    def velocity(self) -> Array:
        return np.array(self.x[3:6])

    @property
    def attitude(self) -> Array:
        return np.array(self.x[6:10])

    @property
    def body_rate(self) -> Array:
        return np.array(self.x[10:13])

    @property
    def yaw_quaternion(self) -> Array:
        """q_vψ, the twist of q_v about y_v (3.1)."""
        return np.array(yaw_twist(self.x[6:10]))

    @property
    def on_ground(self) -> bool:
        return self.x[1] <= self._lo[1] + 1e-6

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
        if self.armed:
            phi, theta, wd = self.pid.desired_angles(sticks)
            grounded = self.on_ground
            T, tx, ty, tz, _ = self.pid.wrench(phi, theta, wd, sticks.thrust, q,
                                               (x[10], x[11], x[12]), dt_s,
                                               integrate=not grounded)
            self.phi_d, self.theta_d, self.yaw_rate_d = phi, theta, wd
        else:
            T, tx, ty, tz = 0.0, 0.0, 0.0, 0.0
            grounded = self.on_ground
        m, g = self.params.mass_kg, self.params.g
        if grounded and T <= m * g:
            # Ground contact: resting on the floor, level, keeping its heading.
            w = yaw_twist(q)
            x[3] = x[4] = x[5] = 0.0
            x[6], x[7], x[8], x[9] = w
            x[10] = x[11] = x[12] = 0.0
            self.pid.reset()
            self.thrust_N, self.torque_Nm = T, (0.0, 0.0, 0.0)
            self.t_s += dt_s
            return
        self.thrust_N, self.torque_Nm = T, (tx, ty, tz)
        xa = self._xa
        xa[:] = x
        self._stepper.step(xa, T, (tx, ty, tz), dt_s, out=xa)
        xa[0:3], xa[3:6] = self.workspace.clamp(xa[0:3], xa[3:6])  # box (3.9)
        self.x = xa.tolist()
        self.t_s += dt_s

    def advance(self, sticks: Sticks, duration_s: float, dt_s: float) -> int:
        """``round(duration/dt)`` steps with the sticks held; returns the step count."""
        n = max(0, round(duration_s / dt_s))
        for _ in range(n):
            self.step(sticks, dt_s)
        return n

    def tilt_rad(self) -> float:
        """Angle between the body y axis and y_v."""
        t = tilt_of(self.x[6:10])
        return 2.0 * math.acos(max(-1.0, min(1.0, t[0])))
