"""The real drone with Betaflight in the loop: the project's quaternion model (2.60)–(2.62)
and rotors (2.1)–(2.4), driven by the firmware's motor outputs.

Per control period (:meth:`BetaflightVehicle.step`):

1. when an RC frame is due (``rc_rate_hz``): the outer law (3.13) with the envelope
   (:meth:`QuaternionController.force_bounded`) gives F_u, and :mod:`slave.betaflight.sticks`
   turns it into sticks (acro: the body rates of (3.15); angle: the attitude of (3.14))
   and a throttle (the motor level for ‖F_u‖ (3.16), plus a slow integral of (wanted −
   output) motor level); one MSP_SET_RAW_RC; the arm switch as :meth:`_check_arming`
   flips it;
2. the MSP replies read (MSP_STATUS_EX: armed, arming-disable flags);
3. per physics substep: one ``fdm_packet`` to the firmware, its newest motor values in,
   the rotors follow them (ω = m ω_max, first-order lag of (2.4)), one RK4 step, the
   floor.

It streams with or without a reference (``streams``): the firmware needs its sensors
also on the ground. The ``drone`` attribute is the small monitor the site's summary reads
(limit ticks, largest tilt), as :class:`common.sim.emulated_drone.EmulatedDrone` has.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from common.control.bounded_force import FLAG_SPEED, FLAG_THRUST, FLAG_TILT
from common.control.envelope import Envelope
from common.control.quaternion_feedback import QuaternionController, QuaternionGains
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.quaternion_model import QuaternionModel
from common.models.rotors import MotorSet
from common.models.state import OMEGA, POS, QUAT, VEL, make_state
from common.sim import kernels as kern
from common.sim.integrators import QuaternionStepper
from slave.betaflight import frames
from slave.betaflight.config import BetaflightConfig
from slave.betaflight.fc import FlightController, idle_rc
from slave.betaflight.sticks import (
    MOTOR_IDLE,
    motor_level_for,
    rate_sticks_for,
    sticks_for,
    throttle_us,
)
from slave.plant import Motors, ground_contact, rest_on_ground
from slave.reference import RefR

log = logging.getLogger(__name__)

ARM_CLEAR_S = 0.3
"""The arm switch goes high once fresh statuses show no flag for this long (the firmware
notices a pause in the RC stream up to 150 ms late, RXLOSS_TRIGGER_INTERVAL)."""

@dataclass
class ArmRequest:
    """An arm asked for at ``asked_s``; the switch went high at ``switch_high_s``.
    Betaflight latches ARM_SWITCH when the switch is high while anything else blocks
    arming (a start-up pause in the RC stream is enough), so it goes high only once a
    fresh status shows no flag."""

    asked_s: float
    switch_high_s: float | None = None
    refused: bool = False
    clear_since_s: float | None = None


class Monitor:
    """The limit counters and largest tilt the site's summary reads."""

    def __init__(self, vehicle: BetaflightVehicle, period_s: float) -> None:
        self._v = vehicle
        self.control_period_s = period_s
        self.reset_monitor()

    def reset_monitor(self) -> None:
        self.ticks = {"ticks": 0, "tilt": 0, "thrust": 0, "rate": 0, "speed": 0}
        self.min_cos_tilt = 1.0

    @property
    def state(self) -> Array:
        return self._v.x.copy()

    @property
    def limit_ticks(self) -> dict[str, int]:
        return dict(self.ticks)

    def monitor_value(self, index: int) -> float:
        return float(self.ticks["speed"]) if index == kern.M_SPEED else 0.0

    @property
    def max_tilt_rad(self) -> float:
        return math.acos(min(max(self.min_cos_tilt, -1.0), 1.0))

    def reset(self, *_a: object, **_k: object) -> None:
        """(the emulated drone's warm-up calls; nothing to compile here)"""

    def step(self, *_a: object) -> None:
        """(the emulated drone's warm-up calls; nothing to compile here)"""


class BetaflightVehicle:
    streams = True

    def __init__(self, params: QuadParams, gains: QuaternionGains, fc: FlightController,
                 cfg: BetaflightConfig, *, dt_s: float = 1e-3, control_rate_hz: float = 500.0,
                 ground_z_m: float = 0.0, envelope: Envelope | None = None,
                 max_step_s: float = 0.02) -> None:
        self.params = params
        self.fc = fc
        self.cfg = cfg
        self.dt_s = dt_s
        self.ground_z_m = ground_z_m
        self.max_step_s = max_step_s
        self.backend = "betaflight-sitl"
        self.model = QuaternionModel.from_params(params, up="z")
        self.stepper = QuaternionStepper(self.model)
        self.rotors = MotorSet(params.rotors)
        self.omega_max = params.rotors.omega_max_rad_s
        self.ctrl = QuaternionController(params.mass_kg, params.inertia_in("z"), gains,
                                         g=params.g, up="z", envelope=envelope)
        self.x = make_state((0.0, 0.0, ground_z_m))
        self.motors = Motors.OFF
        self.ground_contacts = 0
        self.trim = 0.0
        self.drone = Monitor(self, 1.0 / control_rate_hz)
        self._arm: ArmRequest | None = None
        self.T_last = 0.0
        self._next_rc = 0.0

    # -- what the site reads -----------------------------------------------------------
    @property
    def state(self) -> Array:
        return self.x.copy()

    @property
    def motor_speeds(self) -> Array:
        return self.rotors.speeds_rad_s.copy()

    @property
    def motor_commands(self) -> Array:
        return self.rotors.command_rad_s.copy()

    def thrust_N(self) -> float:
        w = self.rotors.speeds_rad_s
        return float(self.params.rotors.k_f * np.sum(w * w))

    def set_motors(self, motors: Motors) -> None:
        """off: AUX1 low (disarm); spin / fly: arm through Betaflight (:meth:`_check_arming`)."""
        if motors is not Motors.OFF and self.motors is Motors.OFF:
            self._arm = ArmRequest(time.monotonic())
        if motors is Motors.OFF:
            self._arm = None
            self.trim = 0.0
        self.motors = motors

    @property
    def fc_armed(self) -> bool:
        st = self.fc.status
        return bool(st is not None and st.armed)

    # -- one control period ------------------------------------------------------------
    def step(self, ref: RefR | None, duration_s: float) -> None:
        now = time.monotonic()
        if now >= self._next_rc:  # the law and RC at rc_rate_hz, as a receiver sends it
            period = 1.0 / self.cfg.rc_rate_hz
            self.fc.send_rc(self._rc(ref, period))
            self._next_rc = max(self._next_rc + period, now - 0.5 * period)
        self.fc.poll(now)
        self._check_arming(now)
        n = max(1, round(min(duration_s, self.max_step_s) / self.dt_s))
        for _ in range(n):
            self._substep()

    def _rc(self, ref: RefR | None, dt: float) -> list[int]:
        if self.motors is Motors.OFF:
            return idle_rc(armed=False)
        if self._arm is not None and self._arm.switch_high_s is None:
            return idle_rc(armed=False)  # the switch is flipped once nothing blocks arming
        if self.motors is Motors.SPIN or ref is None or not self.fc_armed:
            return idle_rc(armed=True)  # throttle low until Betaflight has armed
        x = self.x
        F, flags = self.ctrl.force_bounded(x[POS], x[VEL], ref.xi, ref.xi_dot)
        F = np.asarray(F, float)
        d = self.drone
        d.ticks["ticks"] += 1
        for name, bit in (("tilt", FLAG_TILT), ("thrust", FLAG_THRUST), ("speed", FLAG_SPEED)):
            if int(flags) & bit:
                d.ticks[name] += 1
        if self.cfg.mode == "acro":
            roll, pitch, yaw = rate_sticks_for(F, ref.q_psi, x[QUAT], self.ctrl, self.cfg)
        else:
            roll, pitch, yaw = sticks_for(F, ref.q_psi, x[QUAT], self.cfg)
        level = motor_level_for(float(np.linalg.norm(F)), self.params.rotors.f_max_N)
        out = float(np.mean(frames.rotor_values(self.fc.motors_out)))
        if out > MOTOR_IDLE + 0.01:  # armed and flying: trim toward the level asked for
            self.trim += self.cfg.throttle_trim_gain_1_s * (level - out) * dt
            self.trim = min(max(self.trim, -0.15), 0.15)
        thr = throttle_us(level + self.trim)
        return [frames.stick_us(roll), frames.stick_us(pitch), thr, frames.stick_us(yaw),
                2000, 1000, 1000, 1000]

    @property
    def arm_refusals(self) -> int:
        """Arm requests the firmware refused so far (its arming-disable flags were set)."""
        return len(self.fc.arm_refusals)

    def _check_arming(self, now: float) -> None:
        """The arm switch as a pilot flips it: low until a fresh MSP_STATUS_EX shows no
        arming-disable flag, then high. Not armed ``arm_timeout_s`` after the request (or
        after the flip): the refusal is logged and kept with its flags, and the switch
        goes low again for the next try."""
        req, st = self._arm, self.fc.status
        if req is None or st is None:
            return
        if st.armed and req.switch_high_s is not None:
            self._arm = None
            return
        fresh = self.fc.status_time_s > (req.switch_high_s or req.asked_s)
        if req.switch_high_s is None:
            if not fresh or st.arming_disable_flags != 0:
                req.clear_since_s = None
            elif req.clear_since_s is None:
                req.clear_since_s = self.fc.status_time_s
            if req.clear_since_s is not None and now - req.clear_since_s >= ARM_CLEAR_S:
                req.switch_high_s = now
            elif now - req.asked_s > self.cfg.arm_timeout_s:
                self._refused(st.arming_disable_names, req)
            return
        if now - req.switch_high_s > self.cfg.arm_timeout_s and fresh:
            self._refused(st.arming_disable_names, req)
            self._arm = ArmRequest(now, refused=req.refused)

    def _refused(self, flags: list[str], req: ArmRequest) -> None:
        if req.refused:
            return
        req.refused = True
        self.fc.arm_refusals.append({"flags": flags})
        log.warning("betaflight refused to arm: arming disable flags %s",
                    ", ".join(flags) or "(none reported)")

    def _substep(self) -> None:
        x = self.x
        T = self.T_last
        on_ground = x[2] <= self.ground_z_m + 1e-9 and T < self.params.hover_thrust_N
        # specific force in the body: the thrust alone in the air (2.60), the floor's
        # reaction when resting on it (level: rest_on_ground)
        f_up = self.params.g if on_ground else T / self.params.mass_kg
        fdm = frames.fdm_packet(0.0, x[QUAT], x[OMEGA], (0.0, 0.0, f_up),
                                float(x[2] - self.ground_z_m))
        values = frames.rotor_values(self.fc.exchange(fdm))
        self.rotors.command_rad_s = values * self.omega_max
        T, tau = self.rotors.advance(self.dt_s)
        self.T_last = T
        if self.motors is not Motors.FLY and on_ground:
            self.x = rest_on_ground(x, self.ground_z_m)  # resting: nothing moves
            return
        self.x = self.stepper.step(x, T, tau, self.dt_s)
        if self.x[2] <= self.ground_z_m:
            xg, touched = ground_contact(self.x, self.ground_z_m, T, self.params.hover_thrust_N)
            if touched:
                self.x = np.array(xg, float)
                self.ground_contacts += 1
        cos_tilt = 1.0 - 2.0 * (self.x[7] ** 2 + self.x[8] ** 2)
        self.drone.min_cos_tilt = min(self.drone.min_cos_tilt, cos_tilt)
