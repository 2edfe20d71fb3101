"""The arm switch as the Betaflight backend flips it (slave/betaflight/vehicle.py), on a
stand-in flight controller: no firmware, a controlled clock."""

from __future__ import annotations

import numpy as np

from common.config import ConfigFile
from common.config.paths import DEFAULT_CONFIG
from slave.betaflight import msp
from slave.betaflight.config import BetaflightConfig
from slave.betaflight.vehicle import ARM_CLEAR_S, ArmRequest, BetaflightVehicle
from slave.plant import Motors
from slave.reference import RefR
from slave.site import load_parts

AUX1 = 4
THROTTLE = 2
HOVER = RefR(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


class StandInFC:
    """What the vehicle reads from and sends to FlightController."""

    def __init__(self) -> None:
        self.status: msp.StatusEx | None = None
        self.status_time_s = 0.0
        self.motors_out = (0.0, 0.0, 0.0, 0.0)
        self.arm_refusals: list[dict[str, list[str]]] = []

    def report(self, t_s: float, flags: int = 0, armed: bool = False) -> None:
        self.status = msp.StatusEx(125, 0.0, armed, flags, int(armed))
        self.status_time_s = t_s


def _vehicle(fc: StandInFC) -> BetaflightVehicle:
    params, gains, scfg = load_parts(ConfigFile.load(DEFAULT_CONFIG))
    v = BetaflightVehicle(params, gains, fc, BetaflightConfig(),  # type: ignore[arg-type]
                          envelope=scfg.envelope)
    v.set_motors(Motors.FLY)
    v._arm = ArmRequest(asked_s=0.0)  # asked at t = 0 (set_motors reads the real clock)
    return v


def test_the_switch_goes_high_only_after_fresh_clear_statuses_and_throttle_waits() -> None:
    fc = StandInFC()
    v = _vehicle(fc)
    fc.report(0.05, flags=1 << 2)  # RXLOSS: a pause in the RC stream at start-up
    v._check_arming(0.05)
    assert v._rc(HOVER, 0.01)[AUX1] == 1000
    fc.report(0.1)  # clear from here on
    v._check_arming(0.1)
    v._check_arming(0.1 + ARM_CLEAR_S / 2)
    assert v._rc(HOVER, 0.01)[AUX1] == 1000  # not clear long enough yet
    v._check_arming(0.1 + ARM_CLEAR_S + 0.01)
    rc = v._rc(HOVER, 0.01)
    assert rc[AUX1] == 2000 and rc[THROTTLE] == 1000  # switch high, throttle still low
    fc.report(0.5, armed=True)
    v._check_arming(0.5)
    assert v._arm is None
    assert v._rc(HOVER, 0.01)[THROTTLE] > 1500  # the law's collective once armed


def test_a_refusal_is_kept_with_its_flags_and_the_switch_tries_again() -> None:
    fc = StandInFC()
    v = _vehicle(fc)
    throttle_flag = 1 << 7
    for k in range(1, 12):
        fc.report(0.1 * k, flags=throttle_flag)
        v._check_arming(0.1 * k)
    assert fc.arm_refusals == [{"flags": ["THROTTLE"]}]  # logged once, with its reason
    assert v._rc(HOVER, 0.01)[AUX1] == 1000
    # the reason goes away: the switch goes high, Betaflight does not arm in time
    for k in range(12, 20):
        fc.report(0.1 * k)
        v._check_arming(0.1 * k)
    assert v._arm is not None and v._arm.switch_high_s is not None
    for k in range(20, 40):
        fc.report(0.1 * k, flags=1 << 28)  # ARM_SWITCH latched
        v._check_arming(0.1 * k)
    assert v._arm is not None and v._arm.switch_high_s is None  # low again for the next try
    assert len(fc.arm_refusals) == 1  # the same request is reported once


def test_disarm_is_the_switch_low() -> None:
    fc = StandInFC()
    v = _vehicle(fc)
    fc.report(1.0, armed=True)
    v.set_motors(Motors.OFF)
    assert v._arm is None and v._rc(None, 0.01)[AUX1] == 1000


def test_a_refusal_is_counted_for_the_slave_which_aborts_the_arm_on_the_wire() -> None:
    """The vehicle's ``arm_refusals`` count is what the slave turns into the arm's result
    ``aborted: fc_refused`` (slave.modes.flight_controller_refused, wire v3)."""
    from common.link import Command, CommandResult
    from slave.modes import ModeState, flight_controller_refused

    fc = StandInFC()
    v = _vehicle(fc)
    assert v.arm_refusals == 0
    for k in range(1, 12):
        fc.report(0.1 * k, flags=1 << 7)
        v._check_arming(0.1 * k)
    assert v.arm_refusals == 1
    armed = ModeState(armed=True, result=CommandResult.DONE, result_command=Command.ARM)
    out = flight_controller_refused(armed)
    assert (out.result, out.reason) == (CommandResult.ABORTED, "fc_refused")
