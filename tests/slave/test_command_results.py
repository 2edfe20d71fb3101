"""Every command the slave consumes gets a result (slave/modes.py, wire v3, PROTOCOL.md §6):
done, accepted then done, refused with a documented reason, or aborted by a failsafe."""

from __future__ import annotations

from dataclasses import replace

import pytest

from common.link import ABORT_REASONS, REFUSAL_REASONS, Command, CommandResult, Mode
from slave.modes import (
    AIRBORNE,
    ModeConfig,
    ModeState,
    Observation,
    flight_controller_refused,
    step,
)

CFG = ModeConfig()
SESSION = 0x1234
R = CommandResult


def _obs(t: float, counter: int, cmd: Command, **kw: object) -> Observation:
    base: dict[str, object] = dict(t_s=t, ref_age_s=0.0, session=SESSION, command=cmd,
                                   command_counter=counter)
    base.update(kw)
    return Observation(**base)  # type: ignore[arg-type]


def _in(mode: Mode, **kw: object) -> ModeState:
    armed = mode is not Mode.IDLE
    return ModeState(mode=mode, armed=armed, session=SESSION, last_counter=1,
                     anchor_r=(0.0, 0.0, 1.0), **kw)  # type: ignore[arg-type]


# Every (command, mode) pair, with a fresh reference: what the slave must answer.
EXPECTED = {
    (Command.ARM, Mode.IDLE): (R.DONE, ""),
    (Command.ARM, Mode.ARMED): (R.REFUSED, "already_armed"),
    (Command.ARM, Mode.TAKEOFF): (R.REFUSED, "flying"),
    (Command.ARM, Mode.FLYING): (R.REFUSED, "flying"),
    (Command.ARM, Mode.HOLD): (R.ACCEPTED, ""),  # resume
    (Command.ARM, Mode.LANDING): (R.REFUSED, "landing"),  # a pilot's landing
    (Command.ARM, Mode.LANDED): (R.DONE, ""),
    (Command.TAKEOFF, Mode.IDLE): (R.REFUSED, "not_armed"),
    (Command.TAKEOFF, Mode.ARMED): (R.ACCEPTED, ""),
    (Command.TAKEOFF, Mode.TAKEOFF): (R.REFUSED, "flying"),
    (Command.TAKEOFF, Mode.FLYING): (R.REFUSED, "flying"),
    (Command.TAKEOFF, Mode.HOLD): (R.ACCEPTED, ""),  # resume a pilot's hold
    (Command.TAKEOFF, Mode.LANDING): (R.REFUSED, "landing"),
    (Command.TAKEOFF, Mode.LANDED): (R.ACCEPTED, ""),
    (Command.HOLD, Mode.IDLE): (R.REFUSED, "on_ground"),
    (Command.HOLD, Mode.ARMED): (R.REFUSED, "on_ground"),
    (Command.HOLD, Mode.TAKEOFF): (R.DONE, ""),
    (Command.HOLD, Mode.FLYING): (R.DONE, ""),
    (Command.HOLD, Mode.HOLD): (R.REFUSED, "already_holding"),
    (Command.HOLD, Mode.LANDING): (R.REFUSED, "landing"),
    (Command.HOLD, Mode.LANDED): (R.REFUSED, "on_ground"),
    (Command.LAND, Mode.IDLE): (R.REFUSED, "on_ground"),
    (Command.LAND, Mode.ARMED): (R.REFUSED, "on_ground"),
    (Command.LAND, Mode.TAKEOFF): (R.ACCEPTED, ""),
    (Command.LAND, Mode.FLYING): (R.ACCEPTED, ""),
    (Command.LAND, Mode.HOLD): (R.ACCEPTED, ""),
    (Command.LAND, Mode.LANDING): (R.REFUSED, "already_landing"),
    (Command.LAND, Mode.LANDED): (R.REFUSED, "on_ground"),
    (Command.DISARM, Mode.IDLE): (R.REFUSED, "already_disarmed"),
    (Command.DISARM, Mode.ARMED): (R.DONE, ""),
    (Command.DISARM, Mode.TAKEOFF): (R.REFUSED, "flying"),
    (Command.DISARM, Mode.FLYING): (R.REFUSED, "flying"),
    (Command.DISARM, Mode.HOLD): (R.REFUSED, "flying"),
    (Command.DISARM, Mode.LANDING): (R.REFUSED, "flying"),
    (Command.DISARM, Mode.LANDED): (R.DONE, ""),
}


def test_the_table_covers_every_command_in_every_mode() -> None:
    cmds = [c for c in Command if c is not Command.NONE]
    assert set(EXPECTED) == {(c, m) for c in cmds for m in Mode}


@pytest.mark.parametrize(("cmd", "mode"), list(EXPECTED), ids=lambda v: v.value)
def test_every_command_in_every_mode_has_its_result(cmd: Command, mode: Mode) -> None:
    st, _ = step(CFG, _in(mode), _obs(1.0, 2, cmd, on_ground=mode not in AIRBORNE,
                                      position_r=(0.0, 0.0, 1.0 if mode in AIRBORNE else 0.0)))
    assert (st.last_counter, st.result, st.reason, st.result_command) == (
        2, *EXPECTED[(cmd, mode)], cmd)
    if st.result is R.REFUSED:
        assert st.reason in REFUSAL_REASONS
        assert st.mode is mode  # a refusal changes nothing
    else:
        assert st.reason == ""


def test_takeoff_is_accepted_then_done_on_reaching_flying() -> None:
    st, _ = step(CFG, _in(Mode.ARMED), _obs(1.0, 2, Command.TAKEOFF))
    assert (st.mode, st.result) == (Mode.TAKEOFF, R.ACCEPTED)
    st, _ = step(CFG, st, _obs(1.1, 2, Command.TAKEOFF, on_ground=False))
    assert (st.mode, st.result) == (Mode.TAKEOFF, R.ACCEPTED)  # still climbing
    st, _ = step(CFG, st, _obs(1.2, 2, Command.TAKEOFF, on_ground=False, at_target=True))
    assert (st.mode, st.result, st.reason) == (Mode.FLYING, R.DONE, "")


def test_land_is_accepted_then_done_at_touchdown() -> None:
    st, _ = step(CFG, _in(Mode.FLYING), _obs(1.0, 2, Command.LAND, on_ground=False))
    assert (st.mode, st.result) == (Mode.LANDING, R.ACCEPTED)
    st, _ = step(CFG, st, _obs(2.0, 2, Command.LAND, on_ground=True))
    assert (st.mode, st.result) == (Mode.LANDED, R.DONE)


def test_a_failsafe_during_takeoff_aborts_it_with_the_failsafe_as_reason() -> None:
    st, _ = step(CFG, _in(Mode.ARMED), _obs(1.0, 2, Command.TAKEOFF))
    st, _ = step(CFG, st, _obs(1.6, 2, Command.TAKEOFF, ref_age_s=0.6, on_ground=False))
    assert (st.mode, st.result, st.reason) == (Mode.HOLD, R.ABORTED, "link_lost_hold")
    assert st.reason in ABORT_REASONS


def test_a_failsafe_after_a_done_command_leaves_its_result() -> None:
    st = _in(Mode.FLYING, result=R.DONE, result_command=Command.TAKEOFF)
    st, _ = step(CFG, st, _obs(1.6, 1, Command.TAKEOFF, ref_age_s=0.6, on_ground=False))
    assert (st.mode, st.result, st.reason) == (Mode.HOLD, R.DONE, "")


def test_the_packet_that_reveals_a_master_restart_is_refused_with_that_reason() -> None:
    st, _ = step(CFG, _in(Mode.FLYING), _obs(1.0, 1, Command.LAND, session=SESSION + 1,
                                              on_ground=False))
    assert st.mode is Mode.HOLD and st.failsafe == "master_restart"
    assert (st.last_counter, st.result, st.reason) == (1, R.REFUSED, "master_restart")


def test_a_new_master_session_starts_with_no_result() -> None:
    st = _in(Mode.IDLE, result=R.REFUSED, reason="not_armed", result_command=Command.TAKEOFF)
    st, _ = step(CFG, st, _obs(1.0, 0, Command.NONE, session=SESSION + 1))
    assert (st.last_counter, st.result, st.reason) == (0, R.NONE, "")


def test_stale_references_refuse_arm_as_no_fresh_reference() -> None:
    st, _ = step(CFG, _in(Mode.IDLE), _obs(1.0, 2, Command.ARM, ref_age_s=0.7))
    assert (st.mode, st.result, st.reason) == (Mode.IDLE, R.REFUSED, "no_fresh_reference")


def test_a_repeated_counter_does_not_change_the_result() -> None:
    st, _ = step(CFG, _in(Mode.FLYING), _obs(1.0, 2, Command.DISARM, on_ground=False))
    assert (st.result, st.reason, st.ignored) == (R.REFUSED, "flying", 1)
    for k in range(5):
        st, _ = step(CFG, st, _obs(1.01 + k / 100, 2, Command.DISARM, on_ground=False))
    assert (st.result, st.reason, st.ignored) == (R.REFUSED, "flying", 1)


def test_a_flight_controller_refusal_aborts_the_arm_it_asked_for() -> None:
    st, _ = step(CFG, _in(Mode.IDLE), _obs(1.0, 2, Command.ARM))
    assert flight_controller_refused(st).result is R.ABORTED
    assert flight_controller_refused(st).reason == "fc_refused"
    later = replace(st, result=R.DONE, result_command=Command.HOLD)
    assert flight_controller_refused(later) == later  # not about an arm: unchanged
