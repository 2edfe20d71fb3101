"""The emulated real drone as the slave sees it: model + motors + slave controller,
plus the ground it stands on.

:class:`Vehicle` wraps :class:`common.sim.emulated_drone.EmulatedDrone` (numba kernels,
a few µs per control period; its numpy backend is exact but takes ~1–2 ms per 2 ms
period) and adds what the simulator does not know about:

* motor states: ``off`` (idle, landed), ``spin`` (armed: rotors at idle speed, thrust
  far below the weight) and ``fly`` (the controller (3.13)–(3.16) drives the rotors);
* the ground z_r = ``ground_z_m`` (:func:`ground_contact`): the vehicle cannot sink
  below it; resting on it with thrust below the weight, friction stops it and the
  floor levels it (only the yaw is kept).

While the motors are off or spinning the vehicle rests on the ground and the dynamics
are not integrated (nothing moves); take-off starts the integration from that rest.

Given :class:`slave.collision.Contacts`, the obstacles and walls of the world are solid
too: checked and resolved after every step, before the ground (docs/world.md).
"""

from __future__ import annotations

import logging
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from common.control.envelope import Envelope
from common.control.quaternion_feedback import QuaternionGains
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.state import OMEGA, QUAT, VEL, make_state
from common.sim.emulated_drone import EmulatedDrone
from slave.reference import RefR, yaw_of

if TYPE_CHECKING:
    from slave.collision import Contacts

log = logging.getLogger(__name__)


class Motors(Enum):
    OFF = "off"
    SPIN = "spin"
    FLY = "fly"


def make_drone(params: QuadParams, gains: QuaternionGains, dt_s: float, control_rate_hz: float,
               backend: str = "auto", envelope: Envelope | None = None) -> EmulatedDrone:
    """The emulated drone; ``backend`` 'auto' (numba when available), 'numba' or 'numpy';
    ``envelope`` the bounded slave law (None: the thesis's)."""
    return EmulatedDrone(params, gains, dt_s=dt_s, control_rate_hz=control_rate_hz,
                         state=make_state(), backend=backend, envelope=envelope)


def ground_contact(x: ArrayLike, ground_z_m: float, thrust_N: float, weight_N: float
                   ) -> tuple[Array, bool]:
    """Keep the vehicle on or above the floor; (state, whether it was changed).

    Below the floor: put it back on it and cancel the downward velocity. Resting on it
    (thrust below the weight): friction cancels the horizontal velocity and the floor
    cancels the tilt and body rates (the yaw is kept).
    """
    x = np.asarray(x, float)
    if x[2] > ground_z_m:
        return x, False
    x = x.copy()
    x[2] = ground_z_m
    x[5] = max(x[5], 0.0)
    if thrust_N < weight_N:
        x[VEL] = 0.0
        x[QUAT] = yaw_of(x[QUAT])
        x[OMEGA] = 0.0
    return x, True


def rest_on_ground(x: ArrayLike, ground_z_m: float) -> Array:
    """The vehicle at rest on the floor below ``x``: same x, y and yaw, level, still."""
    out = np.asarray(x, float).copy()
    out[2] = ground_z_m
    out[VEL] = 0.0
    out[QUAT] = yaw_of(out[QUAT])
    out[OMEGA] = 0.0
    return out


class Vehicle:
    """Emulated drone + motor state + ground: one control period at a time."""

    streams = False  # stepped only with a reference (nothing moves on the ground)

    def __init__(self, params: QuadParams, gains: QuaternionGains, *, dt_s: float = 1e-3,
                 control_rate_hz: float = 500.0, ground_z_m: float = 0.0,
                 idle_spin_fraction: float = 0.3, backend: str = "auto",
                 max_step_s: float = 0.02, envelope: Envelope | None = None,
                 contacts: Contacts | None = None) -> None:
        self.params = params
        self.contacts = contacts  # the world's obstacles and walls (None: none)
        self.ground_z_m = ground_z_m
        self.max_step_s = max_step_s
        self.drone = make_drone(params, gains, dt_s, control_rate_hz, backend, envelope)
        self.backend = self.drone.backend
        hover_speed = float(np.sqrt(params.hover_thrust_N / 4.0 / params.rotors.k_f))
        self.idle_speed_rad_s = idle_spin_fraction * hover_speed
        self._rest = make_state((0.0, 0.0, ground_z_m))
        self.motors = Motors.OFF
        self.ground_contacts = 0

    @property
    def state(self) -> Array:
        """ξ, ξ̇, q, Ω in R (a copy)."""
        return self.drone.state if self.motors is Motors.FLY else self._rest.copy()

    @property
    def motor_speeds(self) -> Array:
        """Actual rotor speeds (rad/s): 0 when off, idle speed when armed."""
        if self.motors is Motors.FLY:
            return self.drone.motor_speeds
        if self.motors is Motors.SPIN:
            return np.full(4, self.idle_speed_rad_s)
        return np.zeros(4)

    @property
    def motor_commands(self) -> Array:
        """Commanded rotor speeds after saturation (rad/s): 0 off, idle speed armed."""
        if self.motors is Motors.FLY:
            return self.drone.motor_commands
        return self.motor_speeds

    @property
    def arm_refusals(self) -> int:
        """Arm requests a flight controller refused: none, this model arms when told."""
        return 0

    def thrust_N(self) -> float:
        w = self.motor_speeds
        return float(self.params.rotors.k_f * np.sum(w * w))

    def set_motors(self, motors: Motors) -> None:
        """Switch motor state; leaving ``fly`` leaves the vehicle resting where it is
        (this only happens on the ground: at touchdown or before take-off)."""
        if motors is self.motors:
            return
        if self.motors is Motors.FLY:
            self._rest = rest_on_ground(self.drone.state, self.ground_z_m)
            if self.contacts is not None:
                self.contacts.landed()
        elif motors is Motors.FLY:
            idle = np.full(4, self.idle_speed_rad_s)
            self.drone.reset(self._rest, motors="off")
            self.drone.set_state(self._rest, idle, idle)  # take-off starts from idle spin
        self.motors = motors

    def step(self, ref: RefR, duration_s: float) -> None:
        """One control period: reference, controller, motors, dynamics, ground."""
        if self.motors is not Motors.FLY:
            return
        self.drone.set_reference_r(ref.xi, ref.xi_dot, ref.q_psi)
        step_s = min(duration_s, self.max_step_s)
        self.drone.advance(step_s)
        if self.contacts is not None:
            self.contacts.after_step(self.drone, step_s)
        x = self.drone.state
        if x[2] > self.ground_z_m:
            return
        x, touched = ground_contact(x, self.ground_z_m, self.thrust_N(),
                                    self.params.hover_thrust_N)
        if touched:
            self.ground_contacts += 1
            self.drone.set_state(x)  # rotors, reference and control phase kept
