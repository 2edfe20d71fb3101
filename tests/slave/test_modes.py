"""The slave's mode machine and failsafe (slave/modes.py), driven with a fake clock."""

from __future__ import annotations

from dataclasses import replace

import pytest

from common.config import ConfigError, ConfigFile
from common.link import Command, Mode
from slave.modes import (
    FAILSAFE_OK,
    LINK_LOST_DISARM,
    LINK_LOST_HOLD,
    LINK_LOST_LAND,
    MASTER_RESTART,
    ModeConfig,
    ModeState,
    Observation,
    step,
)

CFG = ModeConfig()
SESSION = 0x1234


class Pilot:
    """A fake master + vehicle: the counter increments on each new command."""

    def __init__(self) -> None:
        self.t = 0.0
        self.last_rx = 0.0
        self.counter = 0
        self.command = Command.NONE
        self.session = SESSION
        self.state = ModeState()
        self.moves: list[tuple[Mode, Mode, str]] = []

    def obs(self, **kw: object) -> Observation:
        base: dict[str, object] = dict(
            t_s=self.t, ref_age_s=self.t - self.last_rx, session=self.session,
            command=self.command, command_counter=self.counter,
        )
        base.update(kw)
        return Observation(**base)  # type: ignore[arg-type]

    def tick(self, dt: float = 0.002, *, link: bool = True, **kw: object) -> ModeState:
        self.t += dt
        if link:
            self.last_rx = self.t
        self.state, moves = step(CFG, self.state, self.obs(**kw))
        self.moves += [(m.source, m.target, m.cause) for m in moves]
        return self.state

    def send(self, cmd: Command, **kw: object) -> ModeState:
        self.counter += 1
        self.command = cmd
        return self.tick(**kw)

    def silence(self, seconds: float, **kw: object) -> ModeState:
        """No reference for ``seconds`` (ticks of 2 ms)."""
        for _ in range(round(seconds / 0.002)):
            self.tick(link=False, **kw)
        return self.state

    def fly(self) -> None:
        self.send(Command.ARM)
        self.send(Command.TAKEOFF)
        self.tick(at_target=True, on_ground=False)
        assert self.state.mode is Mode.FLYING


def test_starts_idle_disarmed() -> None:
    s = ModeState()
    assert (s.mode, s.armed, s.failsafe, s.motors_on) == (Mode.IDLE, False, FAILSAFE_OK, False)


def test_nominal_cycle_every_transition() -> None:
    p = Pilot()
    assert p.send(Command.ARM).mode is Mode.ARMED and p.state.armed and p.state.motors_on
    assert p.send(Command.TAKEOFF).mode is Mode.TAKEOFF
    assert p.tick(on_ground=False).mode is Mode.TAKEOFF  # not yet at target
    assert p.tick(at_target=True, on_ground=False).mode is Mode.FLYING
    assert p.send(Command.HOLD, position_r=(1.0, 2.0, 1.5), on_ground=False).mode is Mode.HOLD
    assert p.state.anchor_r == (1.0, 2.0, 1.5)
    # resume: through take-off (a rate-limited rejoin), then flying
    assert p.send(Command.TAKEOFF, on_ground=False).mode is Mode.TAKEOFF
    assert p.tick(at_target=True, on_ground=False).mode is Mode.FLYING
    assert p.send(Command.LAND, position_r=(0.5, 0.5, 1.0), on_ground=False).mode is Mode.LANDING
    assert p.state.anchor_r == (0.5, 0.5, 1.0)
    assert p.tick(on_ground=False).mode is Mode.LANDING
    assert p.tick(on_ground=True).mode is Mode.LANDED and p.state.armed
    assert not p.state.motors_on
    assert p.send(Command.DISARM).mode is Mode.IDLE and not p.state.armed
    assert [m[2] for m in p.moves] == ["arm", "takeoff", "at_target", "hold", "resume",
                                       "at_target", "land", "touchdown", "disarm"]


def test_other_transitions() -> None:
    p = Pilot()
    p.send(Command.ARM)
    assert p.send(Command.DISARM).mode is Mode.IDLE            # armed -> idle
    p.send(Command.ARM)
    p.send(Command.TAKEOFF)
    assert p.send(Command.LAND, on_ground=True).mode is Mode.LANDED  # still on the ground
    p.send(Command.TAKEOFF)
    assert p.send(Command.LAND, on_ground=False).mode is Mode.LANDING  # take-off -> landing
    p.tick(on_ground=True)
    assert p.state.mode is Mode.LANDED
    assert p.send(Command.TAKEOFF).mode is Mode.TAKEOFF         # landed (armed) -> take-off
    p.send(Command.HOLD, on_ground=False)
    assert p.state.mode is Mode.HOLD                            # take-off -> hold
    assert p.send(Command.LAND, on_ground=False).mode is Mode.LANDING  # hold -> landing
    p.tick(on_ground=True)
    assert p.send(Command.ARM).mode is Mode.ARMED               # landed -> armed


def test_commands_act_once_per_counter() -> None:
    p = Pilot()
    p.send(Command.ARM)
    p.send(Command.DISARM)
    assert p.state.mode is Mode.IDLE
    for _ in range(50):  # the master keeps repeating (DISARM, n); ARM is not repeated
        p.tick()
    p.command = Command.ARM  # same counter as the DISARM: not a new command
    p.tick()
    assert p.state.mode is Mode.IDLE
    assert p.state.last_counter == 2


def test_refused_commands() -> None:
    p = Pilot()
    assert p.send(Command.TAKEOFF).mode is Mode.IDLE   # not armed
    assert p.send(Command.LAND).mode is Mode.IDLE
    p.fly()
    assert p.send(Command.DISARM, on_ground=False).mode is Mode.FLYING  # no kill in the air
    assert p.send(Command.ARM, on_ground=False).mode is Mode.FLYING
    assert p.state.ignored == 4


def test_stale_link_refuses_arm_and_takeoff() -> None:
    p = Pilot()
    p.counter, p.command = 1, Command.ARM
    p.tick(ref_age_s=0.6)
    assert p.state.mode is Mode.IDLE
    p.tick(ref_age_s=None, session=None)
    assert p.state.mode is Mode.IDLE


def test_untrusted_command_is_not_consumed() -> None:
    p = Pilot()
    p.counter, p.command = 1, Command.ARM
    p.tick(command_trusted=False)
    assert p.state.mode is Mode.IDLE and p.state.last_counter == 0
    p.tick()  # the same packet, now confirmed (echoes our session)
    assert p.state.mode is Mode.ARMED



@pytest.mark.parametrize("mode_cmd", [None, Command.HOLD])
def test_failsafe_hold_then_land_timings(mode_cmd: Command | None) -> None:
    p = Pilot()
    p.fly()
    if mode_cmd is not None:
        p.send(mode_cmd, on_ground=False)
    t_lost = p.t
    hold_t = land_t = None
    while p.t - t_lost < 6.0:
        before = p.state
        p.tick(link=False, on_ground=False)
        if before.failsafe == FAILSAFE_OK and p.state.failsafe == LINK_LOST_HOLD:
            hold_t = p.t - t_lost
        if before.mode is Mode.HOLD and p.state.mode is Mode.LANDING:
            land_t = p.t - t_lost
    assert hold_t == pytest.approx(CFG.hold_after_s, abs=0.0021)
    assert land_t == pytest.approx(CFG.land_after_s, abs=0.0021)
    assert p.state.mode is Mode.LANDING and p.state.failsafe == LINK_LOST_LAND
    p.tick(link=False, on_ground=True)
    assert p.state.mode is Mode.LANDED and not p.state.armed  # landed and disarmed


def test_short_gaps_do_not_trigger() -> None:
    p = Pilot()
    p.fly()
    for _ in range(20):
        p.silence(0.48, on_ground=False)
        p.tick(on_ground=False)
    assert p.state.mode is Mode.FLYING and p.state.failsafe == FAILSAFE_OK


def test_takeoff_link_loss_holds() -> None:
    p = Pilot()
    p.send(Command.ARM)
    p.send(Command.TAKEOFF)
    p.silence(0.5, on_ground=False)
    assert p.state.mode is Mode.HOLD and p.state.failsafe == LINK_LOST_HOLD


def test_armed_on_ground_link_loss_disarms() -> None:
    p = Pilot()
    p.send(Command.ARM)
    p.silence(0.5)
    assert p.state.mode is Mode.IDLE and not p.state.armed
    assert p.state.failsafe == LINK_LOST_DISARM


def test_resume_needs_fresh_refs_and_new_arm() -> None:
    p = Pilot()
    p.fly()
    p.silence(1.0, on_ground=False)
    assert p.state.mode is Mode.HOLD
    # fresh references alone: still holding
    for _ in range(100):
        p.tick(on_ground=False)
    assert p.state.mode is Mode.HOLD
    # a take-off (or hold) command is not a re-arm
    p.send(Command.TAKEOFF, on_ground=False)
    assert p.state.mode is Mode.HOLD
    # a new arm command on a stale link does nothing (and is consumed)
    p.counter += 1
    p.command = Command.ARM
    p.tick(link=False, on_ground=False, ref_age_s=0.7)
    assert p.state.mode is Mode.HOLD
    # fresh + new arm: resume (through take-off), failsafe cleared
    p.send(Command.ARM, on_ground=False)
    assert p.state.mode is Mode.TAKEOFF and p.state.failsafe == FAILSAFE_OK
    p.tick(at_target=True, on_ground=False)
    assert p.state.mode is Mode.FLYING


def test_resume_during_failsafe_landing() -> None:
    p = Pilot()
    p.fly()
    p.silence(5.1, on_ground=False)
    assert p.state.mode is Mode.LANDING
    p.tick(on_ground=False)
    assert p.state.mode is Mode.LANDING  # fresh refs alone do not stop the landing
    p.send(Command.ARM, on_ground=False)
    assert p.state.mode is Mode.TAKEOFF and p.state.failsafe == FAILSAFE_OK


def test_rearm_after_failsafe_landing() -> None:
    p = Pilot()
    p.fly()
    p.silence(5.1, on_ground=False)
    p.tick(link=False, on_ground=True)
    assert (p.state.mode, p.state.armed) == (Mode.LANDED, False)
    assert p.send(Command.TAKEOFF).mode is Mode.LANDED  # disarmed: needs an arm first
    assert p.send(Command.ARM).mode is Mode.ARMED and p.state.failsafe == FAILSAFE_OK
    assert p.send(Command.TAKEOFF).mode is Mode.TAKEOFF


def test_pilot_landing_is_not_interrupted_by_arm() -> None:
    p = Pilot()
    p.fly()
    p.send(Command.LAND, on_ground=False)
    assert p.send(Command.ARM, on_ground=False).mode is Mode.LANDING


def test_master_restart_in_flight_holds_until_new_arm() -> None:
    p = Pilot()
    p.fly()
    p.session, p.counter, p.command = 0x9999, 1, Command.ARM  # restarted master, first packet
    p.tick(on_ground=False)
    assert p.state.mode is Mode.HOLD and p.state.failsafe == MASTER_RESTART
    assert p.state.session == 0x9999 and p.state.last_counter == 1
    p.tick(on_ground=False)
    assert p.state.mode is Mode.HOLD
    p.send(Command.ARM, on_ground=False)  # counter 2 of the new session
    assert p.state.mode is Mode.TAKEOFF and p.state.failsafe == FAILSAFE_OK


def test_new_session_counts_from_zero() -> None:
    p = Pilot()
    for _ in range(5):
        p.send(Command.NONE)
    p.session, p.counter = 0x5555, 0  # restarted master while idle
    p.tick()
    assert p.send(Command.ARM).mode is Mode.ARMED


def test_config_section_and_errors() -> None:
    cf = ConfigFile.from_dict({"slave": {"hold_after_s": 0.3, "land_after_s": 2.0}}, "x.toml")
    c = ModeConfig.from_section(cf.section("slave"))
    assert (c.hold_after_s, c.land_after_s) == (0.3, 2.0)
    bad = ConfigFile.from_dict({"slave": {"hold_after_s": 3.0, "land_after_s": 2.0}}, "x.toml")
    with pytest.raises(ConfigError, match=r"slave\.land_after_s.*x\.toml"):
        ModeConfig.from_section(bad.section("slave"))
    with pytest.raises(ValueError, match="hold_after_s"):
        replace(CFG, hold_after_s=9.0)


def test_default_config_has_slave_section() -> None:
    cf = ConfigFile.load("configs/default.toml")
    c = ModeConfig.from_section(cf.section("slave", required=False))
    assert c.hold_after_s == 0.5 and c.land_after_s == 5.0
