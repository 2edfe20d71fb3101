"""Teleoperation messages of design §6: what the master and the slave say to each other.

Two payloads travel on the link, each inside an envelope (:class:`Header`):

* :class:`Reference`, master → slave at ``rate_hz`` (100 Hz): the virtual drone's
  position ξ_v, velocity ξ̇_v, attitude q_v and yaw quaternion q_vψ (all in the virtual
  frame V, y up), plus a pilot command (arm, take-off, land, hold, disarm) with a
  counter, so a command repeated in several packets for robustness is acted on once.
* :class:`StateReport`, slave → master at ``rate_hz``: the emulated drone's ξ_r, ξ̇_r,
  q_r, Ω_r (real frame R, z up), its four rotor speeds, its mode and failsafe state,
  its loop statistics and how old the reference it used was.

The dataclasses here are the API; the short keys in :data:`REFERENCE_KEYS` and
:data:`STATE_KEYS` are the wire format (``common.link.codec`` packs and checks them).
The semantic checks (finite numbers, unit quaternions, physical bounds) live here as
pure functions, so encoding and decoding apply exactly the same rules.

Vectors are stored as tuples of floats, so messages are immutable, hashable and compare
by value; pass any array-like (numpy arrays included) to the constructors and use
``np.asarray(ref.xi_v)`` to compute with them.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Final

#: Wire format version; a receiver rejects any other value ("bad_version").
#: 2: the control split of design §9 — Reference ``cm`` (control) and ``f`` (F_u),
#: StateReport ``cm`` (the control the slave applied). A version-1 peer predates them.
#: 3: command results — StateReport ``cr`` (what became of command ``ca``) and ``cw``
#: (why it was refused or aborted), like MAVLink's COMMAND_ACK and MAV_RESULT.
#: 4: scans — :class:`ScanChunk` (``t`` = ``scan``, slave → master), the range sensor's
#: scans in datagram-sized chunks with their poses, times and sensor description.
#: 5: the slave's playout — StateReport ``po`` (what plays its references: off, the
#: buffer, the timeline), ``ph`` (the H it applies), ``lf`` and ``xf`` (the late and the
#: extrapolated fractions), so the page shows the up-link's playout as applied.
#: 6: a sensor description may carry 32 fixed rangers, not 8; the messages are those of v5.
#: 7: a description's rangers (``rg``) are one ``bin`` of float32 unit vectors, 12 bytes a
#: ranger, not lists of float64 (28 bytes a ranger): ``scan2d``'s 26 fit a datagram's
#: first chunk beside its beams; the messages are otherwise those of v6.
VERSION: Final = 7

#: What each wire version added, for the ``bad_version`` hint of an older peer.
VERSION_ADDED: Final = {2: "the [control] fields of v2", 3: "the command results of v3",
                        4: "the scans of v4", 5: "the playout fields of v5",
                        6: "the 32 rangers of v6", 7: "the float32 rangers of v7"}

#: What ``StateReport.playout`` may say: the slave uses each reference as it comes, holds
#: them in the completeness-first buffer (common.link.playout), or plays their timeline
#: (common.link.timeline).
PLAYOUTS: Final = ("off", "buffer", "timeline")

#: The playout's figures are sent as integers (wire v5, a few bytes each at 100 Hz): H in
#: whole milliseconds, the fractions in steps of 1/10000; a StateReport holds them so.
FRACTION_STEPS: Final = 10_000


def _quantised(x: float, steps: float) -> float:
    """``x`` rounded to 1/``steps`` (as the wire carries it); non-finite values as they
    are (the checks refuse them)."""
    return round(x * steps) / steps if math.isfinite(x) else x

#: What ``Reference.control`` may say: the slave's own position loop, or the master's
#: force command F_u (design §9, ground control).
CONTROLS: Final = ("onboard", "ground")

#: What ``StateReport.control`` may say: the two above, or the slave's onboard hold after
#: the ground loop misbehaved (slave.force_mode).
APPLIED_CONTROLS: Final = ("onboard", "ground", "fallback")

#: Largest force command accepted (N): far above any small quadrotor's thrust.
MAX_FORCE_N: Final = 1000.0

#: Largest datagram a receiver accepts, HMAC tag included ("too_large").
MAX_DATAGRAM_BYTES: Final = 1024

#: A quaternion on the wire must satisfy | ‖q‖ − 1 | ≤ this ("not_unit_quaternion").
UNIT_QUATERNION_TOL: Final = 1e-3

# Physical bounds ("out_of_bounds"): generous for a small indoor quadrotor, tight enough
# that a corrupted or hostile value cannot ask for something absurd.
MAX_POSITION_M: Final = 1000.0
MAX_VELOCITY_M_S: Final = 100.0
MAX_BODY_RATE_RAD_S: Final = 100.0
MAX_ROTOR_SPEED_RAD_S: Final = 10_000.0
MAX_LOOP_HZ: Final = 100_000.0
MAX_MS: Final = 3_600_000.0  # one hour, for ages and period errors in milliseconds
MAX_COUNTER: Final = 2**64 - 1
MAX_COMMAND_COUNTER: Final = 2**32 - 1

_TOKEN = re.compile(r"[A-Za-z0-9_.\-]{1,24}")
_SENDER = re.compile(r"[A-Za-z0-9_.\-]{1,16}")
MAX_PILOT_CHARS: Final = 32


class Command(StrEnum):
    """A pilot command carried by every :class:`Reference` (``NONE`` most of the time)."""

    NONE = "none"
    ARM = "arm"
    TAKEOFF = "takeoff"
    LAND = "land"
    HOLD = "hold"
    DISARM = "disarm"


class Mode(StrEnum):
    """Flight mode of the slave, reported in every :class:`StateReport`."""

    IDLE = "idle"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    FLYING = "flying"
    HOLD = "hold"
    LANDING = "landing"
    LANDED = "landed"


class CommandResult(StrEnum):
    """What became of the latest command the slave consumed (StateReport ``cr``, wire v3).

    ``NONE``: no command consumed from this master session yet. ``ACCEPTED``: acted on,
    its manoeuvre under way (a take-off climbing, a landing descending). ``DONE``: its
    effect is complete (armed, disarmed, holding, flying after a take-off, on the ground
    after a landing). ``REFUSED``: not acted on, and nothing changed; the reason says why.
    ``ABORTED``: acted on, then cut short before it was done (a take-off ended by a
    failsafe hold); the reason says by what.
    """

    NONE = "none"
    ACCEPTED = "accepted"
    DONE = "done"
    REFUSED = "refused"
    ABORTED = "aborted"


#: Why a command was refused (``cw`` with ``cr`` = refused), by the mode it met.
REFUSAL_REASONS: Final = {
    "flying": "disarm, arm or take-off while in the air (land first)",
    "not_armed": "take-off while disarmed (arm first)",
    "on_ground": "hold or land on the ground",
    "failsafe_latched": "take-off after a failsafe (it takes a new arm)",
    "landing": "arm or take-off during a pilot's landing",
    "already_armed": "arm while armed on the ground",
    "already_disarmed": "disarm while disarmed",
    "already_holding": "hold while holding",
    "already_landing": "land while landing",
    "no_fresh_reference": "arm or take-off without a reference younger than hold_after_s",
    "master_restart": "the command rode in the packet that revealed a master restart",
}
#: Why an accepted command was cut short (``cw`` with ``cr`` = aborted).
ABORT_REASONS: Final = {
    "link_lost_hold": "the link went silent: the slave holds (re-arm to resume)",
    "master_restart": "a new master session: the slave holds (re-arm to resume)",
    "fc_refused": "the flight controller refused to arm (its arming checks)",
}


class MessageType(StrEnum):
    """The ``t`` field of the envelope."""

    REFERENCE = "ref"
    STATE = "state"
    SCAN = "scan"  # wire v4


#: The types a side decodes, by the one it mainly receives: the master takes state
#: reports and (v4) scans, the slave references ("unexpected_type" for any other).
RECEIVED_TYPES: Final = {
    MessageType.STATE: frozenset({MessageType.STATE, MessageType.SCAN}),
    MessageType.REFERENCE: frozenset({MessageType.REFERENCE}),
}


# ---------------------------------------------------------------------------------------
# Payloads
# ---------------------------------------------------------------------------------------
def _vec(value: Iterable[float], n: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {value!r}") from None
    if len(out) != n:
        raise ValueError(f"{name} must be {n} numbers, got {len(out)}")
    return out


@dataclass(frozen=True)
class Reference:
    """Master → slave: the virtual drone's state in frame V and the pilot's command.

    ``control`` (wire v2) is "onboard" (the slave tracks ξ_v, ξ̇_v with (3.13)–(3.16)) or
    "ground" (the slave applies ``F_u``, the force of (4.89)–(4.90) computed at the
    master, in frame R, N, through its attitude loop (3.14)–(3.16)); ``F_u`` is None
    in onboard control or before the master has a state report.

    ``command_counter`` increases by one each time the pilot issues a new command; the
    master keeps repeating the latest (command, counter) pair in every packet and the
    slave acts when the counter differs from the last one it executed (and reports that
    counter back as :attr:`StateReport.command_ack`).
    """

    xi_v: tuple[float, ...]
    xi_dot_v: tuple[float, ...]
    q_v: tuple[float, ...]
    q_vpsi: tuple[float, ...]
    command: Command = Command.NONE
    command_counter: int = 0
    pilot: str = ""
    control: str = "onboard"
    F_u: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.F_u is not None:
            object.__setattr__(self, "F_u", _vec(self.F_u, 3, "F_u"))
        object.__setattr__(self, "control", str(self.control))
        object.__setattr__(self, "xi_v", _vec(self.xi_v, 3, "xi_v"))
        object.__setattr__(self, "xi_dot_v", _vec(self.xi_dot_v, 3, "xi_dot_v"))
        object.__setattr__(self, "q_v", _vec(self.q_v, 4, "q_v"))
        object.__setattr__(self, "q_vpsi", _vec(self.q_vpsi, 4, "q_vpsi"))
        object.__setattr__(self, "command", Command(self.command))
        object.__setattr__(self, "command_counter", operator.index(self.command_counter))
        object.__setattr__(self, "pilot", str(self.pilot))


@dataclass(frozen=True)
class StateReport:
    """Slave → master: the emulated real drone's state in frame R and its health.

    ``rotor_speeds_rad_s`` are the four commanded rotor speeds ω_i in rad/s (forces are
    f_i = k_f ω_i², design §3). ``ref_age_ms`` is how old (slave receive time minus master
    send stamp, plus the time it waited in the slave) the reference used by the last
    control step was, or ``None`` before the first reference. ``control`` (wire v2) is
    what the slave applied: "onboard", "ground", or "fallback" (its onboard hold after
    the ground loop misbehaved). ``command_result`` and ``command_reason`` (wire v3) say
    what became of command ``command_ack``: accepted, done, or refused/aborted with one
    of :data:`REFUSAL_REASONS` / :data:`ABORT_REASONS` (empty otherwise). ``playout``
    (wire v5, :data:`PLAYOUTS`) is what plays the references the slave's position loop
    tracks, ``playout_ms`` the H it applies (None exactly when "off"), ``late_fraction``
    the share of references that came after their playout time and
    ``extrapolated_fraction`` the share of control steps past the newest reference
    (timeline only; 0 otherwise). They are held as the wire carries them: H in whole
    milliseconds, the fractions to 1/:data:`FRACTION_STEPS`.
    """

    xi_r: tuple[float, ...]
    xi_dot_r: tuple[float, ...]
    q_r: tuple[float, ...]
    omega_r: tuple[float, ...]
    rotor_speeds_rad_s: tuple[float, ...]
    mode: Mode = Mode.IDLE
    failsafe: str = "ok"
    armed: bool = False
    loop_hz: float = 0.0
    period_error_p99_ms: float = 0.0
    overruns: int = 0
    ref_age_ms: float | None = None
    refs_accepted: int = 0
    refs_rejected: int = 0
    command_ack: int = 0
    control: str = "onboard"
    command_result: CommandResult = CommandResult.NONE
    command_reason: str = ""
    playout: str = "off"
    playout_ms: float | None = None
    late_fraction: float = 0.0
    extrapolated_fraction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "playout", str(self.playout))
        if self.playout_ms is not None:
            object.__setattr__(self, "playout_ms", _quantised(float(self.playout_ms), 1))
        for name in ("late_fraction", "extrapolated_fraction"):
            object.__setattr__(self, name, _quantised(float(getattr(self, name)),
                                                      FRACTION_STEPS))
        object.__setattr__(self, "control", str(self.control))
        object.__setattr__(self, "command_result", CommandResult(self.command_result))
        object.__setattr__(self, "command_reason", str(self.command_reason))
        object.__setattr__(self, "xi_r", _vec(self.xi_r, 3, "xi_r"))
        object.__setattr__(self, "xi_dot_r", _vec(self.xi_dot_r, 3, "xi_dot_r"))
        object.__setattr__(self, "q_r", _vec(self.q_r, 4, "q_r"))
        object.__setattr__(self, "omega_r", _vec(self.omega_r, 3, "omega_r"))
        object.__setattr__(
            self, "rotor_speeds_rad_s", _vec(self.rotor_speeds_rad_s, 4, "rotor_speeds_rad_s")
        )
        object.__setattr__(self, "mode", Mode(self.mode))
        object.__setattr__(self, "loop_hz", float(self.loop_hz))
        object.__setattr__(self, "period_error_p99_ms", float(self.period_error_p99_ms))
        if self.ref_age_ms is not None:
            object.__setattr__(self, "ref_age_ms", float(self.ref_age_ms))
        object.__setattr__(self, "armed", bool(self.armed))
        object.__setattr__(self, "failsafe", str(self.failsafe))
        for name in ("overruns", "refs_accepted", "refs_rejected", "command_ack"):
            object.__setattr__(self, name, operator.index(getattr(self, name)))


# ---------------------------------------------------------------------------------------
# Scans (wire v4): the range sensor's scans, slave → master, in datagram-sized chunks
# ---------------------------------------------------------------------------------------
#: A range on the wire is a big-endian uint16 code: 0 invalid (below the minimum range,
#: or a dropout: NaN), 65535 no return (nothing within the range: inf), otherwise the
#: range in steps of RANGE_STEP_M, rounded (error ≤ RANGE_STEP_M / 2).
RANGE_STEP_M: Final = 0.001
RANGE_CODE_INVALID: Final = 0
RANGE_CODE_NO_RETURN: Final = 0xFFFF
#: The longest range a code can carry (65.534 m); a sensor's ranges must stay within.
MAX_SCAN_RANGE_M: Final = (RANGE_CODE_NO_RETURN - 1) * RANGE_STEP_M
#: Most beams a sensor description may have (a scan's beams are numbered 0 … n−1).
MAX_SCAN_BEAMS: Final = 32768
MAX_CHANNELS: Final = 32
MAX_RANGERS: Final = 32
MAX_SENSOR_RATE_HZ: Final = 500.0
MIN_AZIMUTH_STEP_DEG: Final = 0.1
MAX_AZIMUTH_STEP_DEG: Final = 90.0
MAX_NOISE_M: Final = 10.0
MAX_DESCRIPTION_ID: Final = 2**32 - 1


@dataclass(frozen=True)
class SensorDescription:
    """What a receiver needs to rebuild a sensor's beams: the fields of
    :class:`common.world.sensor.SensorSpec`, from which ``SensorSpec.beams()`` is
    deterministic (PROTOCOL.md §3 gives the construction). Carried by the first chunk of
    every scan; the other chunks name it by its id."""

    name: str
    rate_hz: float
    range_min_m: float
    range_max_m: float
    noise_std_m: float
    dropout: float
    scanning: bool
    channels_deg: tuple[float, ...]
    azimuth_step_deg: float
    rangers: tuple[tuple[float, ...], ...]
    ranger_max_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "scanning", bool(self.scanning))
        for name in ("rate_hz", "range_min_m", "range_max_m", "noise_std_m", "dropout",
                     "azimuth_step_deg", "ranger_max_m"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "channels_deg", tuple(float(c) for c in self.channels_deg))
        # (float32 values: a SensorSpec's, or the wire's since v7)
        object.__setattr__(self, "rangers", tuple(_vec(r, 3, "ranger") for r in self.rangers))

    @property
    def azimuths(self) -> int:
        """Azimuth steps of a scan: round(360° / step), at least 1 (0 without channels)."""
        if not self.channels_deg:
            return 0
        return max(1, round(360.0 / self.azimuth_step_deg))

    @property
    def beam_count(self) -> int:
        """Beams of one scan: azimuths × channels + rangers."""
        return self.azimuths * len(self.channels_deg) + len(self.rangers)


@dataclass(frozen=True)
class ScanChunk:
    """Slave → master (wire v4): beams ``first_beam`` … ``first_beam + beam_count − 1`` of
    scan ``scan_index``, their ranges quantised (``codes``: 2 bytes per beam, big-endian,
    see :data:`RANGE_STEP_M`), and the vehicle's pose at the sample times of the first
    and of the last of them (position ξ_r, attitude q_r body → R, stamps on the sender's
    link clock, the envelope's ``ts`` clock), so the receiver interpolates each beam's
    pose. ``description_id`` names the sensor description; ``description`` is that
    description (the first chunk of each scan) or None."""

    scan_index: int
    first_beam: int
    codes: bytes
    t_first_ns: int
    t_last_ns: int
    x_first: tuple[float, ...]
    q_first: tuple[float, ...]
    x_last: tuple[float, ...]
    q_last: tuple[float, ...]
    description_id: int
    description: SensorDescription | None = None

    def __post_init__(self) -> None:
        for name in ("scan_index", "first_beam", "t_first_ns", "t_last_ns", "description_id"):
            object.__setattr__(self, name, operator.index(getattr(self, name)))
        object.__setattr__(self, "codes", bytes(self.codes))
        for name, n in (("x_first", 3), ("q_first", 4), ("x_last", 3), ("q_last", 4)):
            object.__setattr__(self, name, _vec(getattr(self, name), n, name))

    @property
    def beam_count(self) -> int:
        """Beams this chunk carries."""
        return len(self.codes) // 2


Payload = Reference | StateReport | ScanChunk


@dataclass(frozen=True)
class Header:
    """The envelope every datagram carries (design §6).

    * ``sender``: short id of the sending process ("master", "slave", "drone1"…).
    * ``session``: random non-zero 64-bit id chosen when the sending process starts; a new
      session from the same sender resets the receiver's sequence window (restart).
    * ``seq``: per-session sequence number, 1, 2, 3… (uint64).
    * ``stamp_ns``: sender's ``time.monotonic_ns()`` at send.
    * ``echo_stamp_ns``: ``stamp_ns`` of the last message accepted from the peer (0 until
      one arrives), and ``echo_hold_ns`` how long it was held before this send, so the
      peer computes RTT = now − echo_stamp_ns − echo_hold_ns without the waiting time.
    * ``echo_session``: the peer's ``session`` that the echo refers to (0 before contact);
      it proves the message was made after hearing the receiver's current session.
    """

    sender: str
    session: int
    seq: int
    stamp_ns: int
    echo_stamp_ns: int = 0
    echo_hold_ns: int = 0
    echo_session: int = 0

    def __post_init__(self) -> None:
        for name in ("session", "seq", "stamp_ns", "echo_stamp_ns", "echo_hold_ns",
                     "echo_session"):
            object.__setattr__(self, name, operator.index(getattr(self, name)))


@dataclass(frozen=True)
class Message:
    """One decoded datagram: envelope plus payload; ``type`` follows from the payload."""

    header: Header
    payload: Payload
    version: int = field(default=VERSION)

    @property
    def type(self) -> MessageType:
        return message_type(self.payload)


def message_type(payload: Payload) -> MessageType:
    """The wire type of a payload object."""
    if isinstance(payload, Reference):
        return MessageType.REFERENCE
    if isinstance(payload, StateReport):
        return MessageType.STATE
    if isinstance(payload, ScanChunk):
        return MessageType.SCAN
    raise TypeError(f"not a link payload: {type(payload).__name__}; use Reference, "
                    "StateReport or ScanChunk")


# ---------------------------------------------------------------------------------------
# Semantic checks, shared by encode and decode. Each returns a reason code or None.
# ---------------------------------------------------------------------------------------
def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _norm(values: Sequence[float]) -> float:
    return math.sqrt(sum(v * v for v in values))


def _is_unit(q: Sequence[float]) -> bool:
    return abs(_norm(q) - 1.0) <= UNIT_QUATERNION_TOL


def _within(values: Sequence[float], bound: float) -> bool:
    return all(abs(v) <= bound for v in values)


def check_header(h: Header) -> str | None:
    """Reason code if the envelope is malformed, else None."""
    if not (isinstance(h.sender, str) and _SENDER.fullmatch(h.sender)):
        return "schema"
    for v in (h.session, h.seq, h.stamp_ns, h.echo_stamp_ns, h.echo_hold_ns, h.echo_session):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_COUNTER:
            return "schema"
    if h.session == 0:
        return "schema"
    return None


def check_reference(r: Reference) -> str | None:
    """Reason code if a reference is not finite, not unit or out of bounds, else None."""
    floats = (*r.xi_v, *r.xi_dot_v, *r.q_v, *r.q_vpsi)
    if not _finite(floats):
        return "non_finite"
    if not (_is_unit(r.q_v) and _is_unit(r.q_vpsi)):
        return "not_unit_quaternion"
    if not (_within(r.xi_v, MAX_POSITION_M) and _within(r.xi_dot_v, MAX_VELOCITY_M_S)):
        return "out_of_bounds"
    if not 0 <= r.command_counter <= MAX_COMMAND_COUNTER:
        return "out_of_bounds"
    if len(r.pilot) > MAX_PILOT_CHARS or not r.pilot.isprintable():
        return "schema"
    if r.control not in CONTROLS:
        return "schema"
    if r.F_u is not None:
        if not _finite(r.F_u):
            return "non_finite"
        if not _within(r.F_u, MAX_FORCE_N):
            return "out_of_bounds"
    return None


def check_state(s: StateReport) -> str | None:
    """Reason code if a state report is not finite, not unit or out of bounds, else None."""
    floats = (*s.xi_r, *s.xi_dot_r, *s.q_r, *s.omega_r, *s.rotor_speeds_rad_s,
              s.loop_hz, s.period_error_p99_ms, s.late_fraction, s.extrapolated_fraction)
    if s.ref_age_ms is not None:
        floats = (*floats, s.ref_age_ms)
    if s.playout_ms is not None:
        floats = (*floats, s.playout_ms)
    if not _finite(floats):
        return "non_finite"
    if not _is_unit(s.q_r):
        return "not_unit_quaternion"
    ok = (
        _within(s.xi_r, MAX_POSITION_M)
        and _within(s.xi_dot_r, MAX_VELOCITY_M_S)
        and _within(s.omega_r, MAX_BODY_RATE_RAD_S)
        and _within(s.rotor_speeds_rad_s, MAX_ROTOR_SPEED_RAD_S)
        and 0.0 <= s.loop_hz <= MAX_LOOP_HZ
        and 0.0 <= s.period_error_p99_ms <= MAX_MS
        and (s.ref_age_ms is None or 0.0 <= s.ref_age_ms <= MAX_MS)
        and (s.playout_ms is None or 0.0 <= s.playout_ms <= MAX_MS)
        and 0.0 <= s.late_fraction <= 1.0 and 0.0 <= s.extrapolated_fraction <= 1.0
        and all(0 <= c <= MAX_COUNTER
                for c in (s.overruns, s.refs_accepted, s.refs_rejected, s.command_ack))
    )
    if not ok:
        return "out_of_bounds"
    if not _TOKEN.fullmatch(s.failsafe) or s.control not in APPLIED_CONTROLS:
        return "schema"
    if not result_reason_valid(s.command_result, s.command_reason):
        return "schema"
    if s.playout not in PLAYOUTS or (s.playout == "off") != (s.playout_ms is None):
        return "schema"  # an H is shown only while one is applied
    return None


def result_reason_valid(result: CommandResult, reason: str) -> bool:
    """A reason exactly when the result needs one, and from the documented list."""
    if result is CommandResult.REFUSED:
        return reason in REFUSAL_REASONS
    if result is CommandResult.ABORTED:
        return reason in ABORT_REASONS
    return reason == ""


def check_description(d: SensorDescription) -> str | None:
    """Reason code if a sensor description is not finite or out of bounds, else None."""
    floats = (d.rate_hz, d.range_min_m, d.range_max_m, d.noise_std_m, d.dropout,
              d.azimuth_step_deg, d.ranger_max_m, *d.channels_deg,
              *(v for r in d.rangers for v in r))
    if not _finite(floats):
        return "non_finite"
    if not _TOKEN.fullmatch(d.name):
        return "schema"
    if len(d.channels_deg) > MAX_CHANNELS or len(d.rangers) > MAX_RANGERS:
        return "schema"
    ok = (0.0 < d.rate_hz <= MAX_SENSOR_RATE_HZ
          and 0.0 <= d.range_min_m < d.range_max_m <= MAX_SCAN_RANGE_M
          and 0.0 < d.ranger_max_m <= MAX_SCAN_RANGE_M
          and 0.0 <= d.noise_std_m <= MAX_NOISE_M and 0.0 <= d.dropout < 1.0
          and MIN_AZIMUTH_STEP_DEG <= d.azimuth_step_deg <= MAX_AZIMUTH_STEP_DEG
          and _within(d.channels_deg, 90.0)
          and all(_is_unit(r) for r in d.rangers)
          and 1 <= d.beam_count <= MAX_SCAN_BEAMS)
    return None if ok else "out_of_bounds"


def check_scan(c: ScanChunk) -> str | None:
    """Reason code if a scan chunk is malformed, not finite, not unit or out of bounds
    (its beams beyond its own description's, or beyond MAX_SCAN_BEAMS), else None."""
    if len(c.codes) % 2 or not c.codes:
        return "schema"
    floats = (*c.x_first, *c.q_first, *c.x_last, *c.q_last)
    if not _finite(floats):
        return "non_finite"
    if not (_is_unit(c.q_first) and _is_unit(c.q_last)):
        return "not_unit_quaternion"
    if c.description is not None:
        reason = check_description(c.description)
        if reason is not None:
            return reason
    beams = MAX_SCAN_BEAMS if c.description is None else c.description.beam_count
    ok = (_within(c.x_first, MAX_POSITION_M) and _within(c.x_last, MAX_POSITION_M)
          and all(0 <= v <= MAX_COUNTER for v in (c.scan_index, c.t_first_ns, c.t_last_ns))
          and c.t_first_ns <= c.t_last_ns
          and 0 <= c.description_id <= MAX_DESCRIPTION_ID
          and 0 <= c.first_beam and c.first_beam + c.beam_count <= beams)
    return None if ok else "out_of_bounds"


def check_payload(p: Payload) -> str | None:
    """Reason code for the payload's semantic checks, else None."""
    if isinstance(p, Reference):
        return check_reference(p)
    if isinstance(p, ScanChunk):
        return check_scan(p)
    return check_state(p)
