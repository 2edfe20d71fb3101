"""Flight modes and link-loss failsafe of the slave: a pure state machine (design §6).

Nothing here reads a clock, a socket or the vehicle: :func:`step` takes the previous
:class:`ModeState` and one :class:`Observation` (time, age of the newest valid reference,
the pilot command it carried, what the vehicle is doing) and returns the next state and
the transitions it made. The slave's loop calls it once per control period; tests call
it with a fake clock.

Modes (``common.link.Mode``) and what moves between them::

    idle ──arm──► armed ──takeoff──► takeoff ──near target──► flying
     ▲              │                  │  ▲                      │  ▲
     │           disarm             land │ resume            hold │ │ resume
     └──disarm── landed ◄──touchdown── landing ◄──land─────── hold ◄┘ │
                                          ▲                           │
                                          └───────────land────────────┘

* idle: on the ground, motors off, disarmed.
* armed: on the ground, motors at idle spin.
* takeoff: climb toward the (mapped) virtual reference along a rate-limited
  reference; flying once within ``capture_radius_m`` of it. Also the way back into
  flying after a hold (it rejoins the virtual drone without a jump).
* flying: tracks the mapped virtual references.
* hold: holds the position captured at entry, keeps the yaw.
* landing: descends at ``landing_speed_m_s`` from the position captured at entry;
  motors off on touchdown → landed.
* landed: on the ground, motors off; ``arm`` → armed, ``takeoff`` → takeoff (if still
  armed), ``disarm`` → idle.

Commands (``common.link.Command``) come with a counter: each is acted on once, when its
counter is newer than the last one seen from the same master session. ``hold`` and
``land`` are accepted in the air; "resume" (from hold back to flying, through takeoff)
is an ``arm`` or ``takeoff`` command while in hold. ``disarm`` in the air is refused
(it would drop the vehicle); land first.

Every consumed command has a result (``ModeState.result``/``reason``, sent back as the
state's ``cr``/``cw``, wire v3, PROTOCOL.md §6): ``done`` when its effect is immediate
(arm, disarm, hold), ``accepted`` while its manoeuvre runs (take-off, resume, land) and
``done`` when it ends (flying, touchdown), ``refused`` with one of
``common.link.REFUSAL_REASONS`` when it does not apply in the mode it met
(:func:`refusal_reason`), ``aborted`` when a failsafe cuts a take-off short.

Failsafe (design §6), from the age of the newest valid reference:

* older than ``hold_after_s`` in takeoff/flying → hold, failsafe ``link_lost_hold``;
* older than ``land_after_s`` in hold → landing, failsafe ``link_lost_land``; on
  touchdown → landed *and disarmed*;
* on the ground while armed, older than ``hold_after_s`` → idle (``link_lost_disarm``);
* a new master session (master restart) while in takeoff/flying → hold
  (``master_restart``), the same situation as a lost link; a command in the packet
  that reveals the restart is not acted on;
* a pilot hold that loses the link is latched as ``link_lost_hold`` too.

While a failsafe is latched, nothing resumes by itself: it takes fresh references
(younger than ``hold_after_s``) **and** a new ``arm`` command; that clears the failsafe.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Final

from common.config import Section, param, read_fields, same_as
from common.link import Command, CommandResult, Mode
from common.sim.loops import SlaveSimConfig

FAILSAFE_OK: Final = "ok"
LINK_LOST_HOLD: Final = "link_lost_hold"
LINK_LOST_LAND: Final = "link_lost_land"
LINK_LOST_DISARM: Final = "link_lost_disarm"
MASTER_RESTART: Final = "master_restart"

AIRBORNE: Final = frozenset({Mode.TAKEOFF, Mode.FLYING, Mode.HOLD, Mode.LANDING})
"""Modes in which the controller flies the vehicle (motors under control)."""
TRACKING: Final = frozenset({Mode.TAKEOFF, Mode.FLYING})
"""Modes that follow the master's references (and so need them)."""


@dataclass(frozen=True)
class ModeConfig:
    """Timings and flight-phase parameters of the ``[slave]`` section."""

    hold_after_s: float = param(0.5, gt=0)
    land_after_s: float = param(5.0, gt=0)
    takeoff_altitude_m: float = param(1.0, gt=0)
    takeoff_speed_m_s: float = param(0.5, gt=0)
    landing_speed_m_s: float = param(0.4, gt=0)
    ground_z_m: float = same_as(SlaveSimConfig, "ground_z_m")
    capture_radius_m: float = param(0.15, gt=0)
    touchdown_height_m: float = param(0.03, gt=0)

    def __post_init__(self) -> None:
        if not 0 < self.hold_after_s < self.land_after_s:
            raise ValueError(f"need 0 < hold_after_s < land_after_s, got {self.hold_after_s} "
                             f"and {self.land_after_s}")

    @classmethod
    def from_section(cls, sec: Section) -> ModeConfig:
        v = read_fields(cls, sec)
        if v["land_after_s"] <= v["hold_after_s"]:
            raise sec.fail("land_after_s", f"must be > hold_after_s ({v['hold_after_s']:g}), "
                                           f"got {v['land_after_s']:g}")
        return cls(**v)


@dataclass(frozen=True)
class Observation:
    """What the machine sees at one control step.

    ``ref_age_s``: seconds since the newest valid reference was received (None: never).
    ``session``: master session id of that reference (None: never).
    ``command``/``command_counter``: the pilot command it carried; ``command_trusted``
    False means "do not act on it yet" (e.g. an HMAC link whose message does not yet
    echo our session): the counter is then not consumed either.
    ``position_r``: vehicle position in R (captured as the hold/landing anchor).
    ``at_target``: in takeoff, the vehicle is within the capture radius of its target.
    ``on_ground``: the vehicle touches the ground (height ≤ touchdown height).
    """

    t_s: float
    ref_age_s: float | None = None
    session: int | None = None
    command: Command = Command.NONE
    command_counter: int = 0
    command_trusted: bool = True
    position_r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    at_target: bool = False
    on_ground: bool = True


@dataclass(frozen=True)
class Transition:
    """One mode change, for the log and the summary."""

    t_s: float
    source: Mode
    target: Mode
    cause: str


@dataclass(frozen=True)
class ModeState:
    """The machine's whole memory."""

    mode: Mode = Mode.IDLE
    armed: bool = False
    failsafe: str = FAILSAFE_OK
    entered_s: float = 0.0
    anchor_r: tuple[float, float, float] | None = None
    session: int | None = None
    last_counter: int = 0
    # What became of command ``last_counter`` (StateReport ``cr``/``cw``, wire v3).
    result: CommandResult = CommandResult.NONE
    reason: str = ""
    result_command: Command = Command.NONE
    # Commands seen but not acted on because they did not apply in the mode they met.
    ignored: int = field(default=0, compare=False)

    @property
    def motors_on(self) -> bool:
        """Motors spinning: armed on the ground or flying."""
        return self.mode is Mode.ARMED or self.mode in AIRBORNE


def fresh(cfg: ModeConfig, obs: Observation) -> bool:
    """A valid reference arrived less than ``hold_after_s`` ago."""
    return obs.ref_age_s is not None and obs.ref_age_s < cfg.hold_after_s


def _go(state: ModeState, obs: Observation, mode: Mode, cause: str,
        out: list[Transition], **changes: Any) -> ModeState:
    out.append(Transition(obs.t_s, state.mode, mode, cause))
    anchor = obs.position_r if mode in (Mode.HOLD, Mode.LANDING, Mode.TAKEOFF) else None
    return replace(state, mode=mode, entered_s=obs.t_s, anchor_r=anchor, **changes)


def _new_command(state: ModeState, obs: Observation) -> tuple[ModeState, Command | None]:
    """Consume the observed command if it is new for this session (acted on once)."""
    if obs.session is None or not obs.command_trusted:
        return state, None
    if obs.session != state.session:
        # A new master session numbers its commands from scratch, and has no result yet.
        state = replace(state, session=obs.session, last_counter=0,
                        result=CommandResult.NONE, reason="", result_command=Command.NONE)
    if obs.command_counter <= state.last_counter:
        return state, None
    state = replace(state, last_counter=obs.command_counter)
    return state, (None if obs.command is Command.NONE else obs.command)


def step(cfg: ModeConfig, state: ModeState, obs: Observation
         ) -> tuple[ModeState, tuple[Transition, ...]]:
    """Advance the machine by one observation; returns the new state and transitions."""
    out: list[Transition] = []
    restarted = (obs.session is not None and state.session is not None
                 and obs.session != state.session)
    state, cmd = _new_command(state, obs)
    state = _failsafe(cfg, state, obs, restarted, out)
    if cmd is not None and restarted:
        # The packet that reveals a master restart cannot also be the re-arm.
        state = _refuse(state, cmd, MASTER_RESTART)
    elif cmd is not None:
        state = _command(cfg, state, obs, cmd, out)
    state = _progress(cfg, state, obs, out)
    return state, tuple(out)


def _failsafe(cfg: ModeConfig, state: ModeState, obs: Observation, restarted: bool,
              out: list[Transition]) -> ModeState:
    age = obs.ref_age_s
    lost_for = float("inf") if age is None else age
    if state.mode in TRACKING and restarted:
        state = _abort(state, MASTER_RESTART)
        return _go(state, obs, Mode.HOLD, MASTER_RESTART, out, failsafe=MASTER_RESTART)
    if state.mode in TRACKING and lost_for >= cfg.hold_after_s:
        state = _abort(state, LINK_LOST_HOLD)
        return _go(state, obs, Mode.HOLD, LINK_LOST_HOLD, out, failsafe=LINK_LOST_HOLD)
    if state.mode is Mode.HOLD and lost_for >= cfg.land_after_s:
        return _go(state, obs, Mode.LANDING, LINK_LOST_LAND, out, failsafe=LINK_LOST_LAND)
    if state.mode is Mode.HOLD and lost_for >= cfg.hold_after_s and state.failsafe == FAILSAFE_OK:
        # A pilot hold that loses the link: from now on it needs a re-arm like any other.
        out.append(Transition(obs.t_s, state.mode, state.mode, LINK_LOST_HOLD))
        return replace(state, failsafe=LINK_LOST_HOLD)
    if state.mode is Mode.ARMED and lost_for >= cfg.hold_after_s:
        return _go(state, obs, Mode.IDLE, LINK_LOST_DISARM, out, armed=False,
                   failsafe=LINK_LOST_DISARM)
    if state.mode is Mode.LANDED and state.armed and lost_for >= cfg.hold_after_s:
        out.append(Transition(obs.t_s, state.mode, state.mode, LINK_LOST_DISARM))
        return replace(state, armed=False, failsafe=LINK_LOST_DISARM)
    return state


def _abort(state: ModeState, why: str) -> ModeState:
    """A failsafe cuts short the take-off (or resume) an accepted command started."""
    if state.result is CommandResult.ACCEPTED and state.mode is Mode.TAKEOFF:
        return replace(state, result=CommandResult.ABORTED, reason=why)
    return state


def _command(cfg: ModeConfig, state: ModeState, obs: Observation, cmd: Command,
             out: list[Transition]) -> ModeState:
    """Act on a new command, or refuse it; either way its result is recorded (wire v3)."""
    mode, ok = state.mode, fresh(cfg, obs)
    if cmd is Command.ARM and ok and mode in (Mode.IDLE, Mode.LANDED):
        state = _go(state, obs, Mode.ARMED, "arm", out, armed=True, failsafe=FAILSAFE_OK)
        return _result(state, cmd, CommandResult.DONE)
    if cmd in (Command.ARM, Command.TAKEOFF) and ok and mode in (Mode.HOLD, Mode.LANDING):
        latched = state.failsafe != FAILSAFE_OK
        if latched and cmd is not Command.ARM:
            return _refuse(state, cmd, "failsafe_latched")  # a failsafe needs a re-arm
        if mode is Mode.LANDING and not latched:
            return _refuse(state, cmd, "landing")  # a pilot's landing stays a landing
        state = _go(state, obs, Mode.TAKEOFF, "resume", out, failsafe=FAILSAFE_OK)
        return _result(state, cmd, CommandResult.ACCEPTED)
    if cmd is Command.TAKEOFF and ok and (
        mode is Mode.ARMED or (mode is Mode.LANDED and state.armed)
    ):
        state = _go(state, obs, Mode.TAKEOFF, "takeoff", out, armed=True)
        return _result(state, cmd, CommandResult.ACCEPTED)
    if cmd is Command.HOLD and mode in TRACKING:
        return _result(_go(state, obs, Mode.HOLD, "hold", out), cmd, CommandResult.DONE)
    if cmd is Command.LAND and mode in (Mode.TAKEOFF, Mode.FLYING, Mode.HOLD):
        return _result(_go(state, obs, Mode.LANDING, "land", out), cmd, CommandResult.ACCEPTED)
    if cmd is Command.DISARM and mode in (Mode.ARMED, Mode.LANDED):
        state = _go(state, obs, Mode.IDLE, "disarm", out, armed=False)
        return _result(state, cmd, CommandResult.DONE)
    return _refuse(state, cmd, refusal_reason(cmd, mode, state.armed, ok))


def refusal_reason(cmd: Command, mode: Mode, armed: bool, fresh_ref: bool) -> str:
    """Why ``cmd`` does not apply in ``mode`` (one of ``REFUSAL_REASONS``, PROTOCOL.md §6).

    Called only for the (command, mode) pairs :func:`_command` does not act on, except
    the two it refuses itself (``failsafe_latched``, ``landing``).
    """
    airborne = mode in AIRBORNE
    if cmd in (Command.ARM, Command.TAKEOFF):
        if mode in TRACKING:
            return "flying"
        if not fresh_ref:
            return "no_fresh_reference"
        if cmd is Command.ARM:
            return "already_armed"  # armed on the ground (idle and landed are acted on)
        return "not_armed"  # idle, or landed after a disarm
    if cmd is Command.DISARM:
        return "flying" if airborne else "already_disarmed"
    if cmd is Command.HOLD:
        return {Mode.HOLD: "already_holding", Mode.LANDING: "landing"}.get(mode, "on_ground")
    if cmd is Command.LAND:
        return "already_landing" if mode is Mode.LANDING else "on_ground"
    raise ValueError(f"no refusal reason for {cmd.value} in {mode.value}")


def _result(state: ModeState, cmd: Command, result: CommandResult,
            reason: str = "") -> ModeState:
    return replace(state, result=result, reason=reason, result_command=cmd)


def _refuse(state: ModeState, cmd: Command, reason: str) -> ModeState:
    state = _result(state, cmd, CommandResult.REFUSED, reason)
    return replace(state, ignored=state.ignored + 1)


def _progress(cfg: ModeConfig, state: ModeState, obs: Observation,
              out: list[Transition]) -> ModeState:
    if state.mode is Mode.TAKEOFF and obs.at_target:
        return _finished(_go(state, obs, Mode.FLYING, "at_target", out))
    if state.mode is Mode.LANDING and obs.on_ground:
        if state.failsafe != FAILSAFE_OK:
            return _finished(_go(state, obs, Mode.LANDED, "touchdown", out, armed=False))
        return _finished(_go(state, obs, Mode.LANDED, "touchdown", out))
    return state


def flight_controller_refused(state: ModeState) -> ModeState:
    """A flight controller refused the arm the last command asked for (its own checks).

    The arm or take-off that asked for motors comes back ``aborted: fc_refused``; the
    machine keeps its mode (the backend tries again; the pilot may land or disarm).
    """
    if state.result_command in (Command.ARM, Command.TAKEOFF) and state.result in (
            CommandResult.DONE, CommandResult.ACCEPTED):
        return replace(state, result=CommandResult.ABORTED, reason="fc_refused")
    return state


def _finished(state: ModeState) -> ModeState:
    """The manoeuvre of an accepted command (take-off, resume, land) reached its end."""
    if state.result is CommandResult.ACCEPTED:
        return replace(state, result=CommandResult.DONE)
    return state
