"""Wire format of the link: msgpack maps, strict validation, CRC-32 or HMAC (design §6).

A datagram is ``body || trailer`` where

* ``body`` is one msgpack map ``{v, t, id, ss, n, ts, ec, eh, es, p}`` (version, type,
  sender id, session id, sequence number, send stamp, echo stamp, echo hold time, echo
  session, payload map with the short keys below);
* ``trailer`` is, when a shared key is configured, the ``tag`` HMAC-SHA256(key, body)
  truncated to its first 16 bytes (128 bits, the truncation RFC 2104 §5 allows; forging
  one still takes ~2^128 tries per datagram), and otherwise the 4-byte ``crc``
  CRC-32(body) (``zlib.crc32``, big-endian).

The CRC is an integrity check, not authentication: anyone can compute it. It catches
what the UDP checksum lets through or never sees (a user-space relay that flips a bit,
a buggy middlebox): CRC-32 detects every error burst up to 32 bits long, so every
single-bit flip, and any other corruption with probability 1 − 2^-32. Without it, more
than half of the single-bit flips of a Reference still decode as a valid message (a
float mantissa, a stamp or a sequence number changed), i.e. a corrupted position
reference would steer the drone.

:func:`decode` trusts nothing: it checks the size before reading anything, the trailer
before parsing (the tag by a constant-time compare), parses with msgpack limits so a
hostile datagram cannot make it allocate much, then checks the exact schema (every key
present, no extra key, exact types and lengths), finite numbers, unit quaternions and
physical bounds. Every failure is a :class:`Rejected` with a short stable reason code
(:data:`REASONS`); no other exception escapes (a fuzz test holds it to that). A trailer
of the other configuration is told apart from a corrupted one, so a configuration
mismatch reads as such in the logs: "unexpected_mac" (the sender has a key, this side
has none), "missing_mac" (this side has a key, the sender has none).

:func:`encode` applies the same semantic checks, so a process never puts on the wire
something its peer would reject (a NaN from a diverged simulation raises here, at the
sender, where it can be debugged).
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import zlib
from typing import Any, Final

import msgpack

from common.link.protocol import (
    FRACTION_STEPS,
    MAX_DATAGRAM_BYTES,
    MAX_RANGERS,
    VERSION,
    VERSION_ADDED,
    Command,
    CommandResult,
    Header,
    Message,
    MessageType,
    Mode,
    Reference,
    ScanChunk,
    SensorDescription,
    StateReport,
    check_header,
    check_payload,
    message_type,
)

#: Length of the truncated HMAC-SHA256 tag appended to the body when a key is set.
TAG_BYTES: Final = 16

#: Length of the CRC-32 trailer appended to the body when no key is set.
CRC_BYTES: Final = 4

#: Shortest shared key accepted (bytes).
MIN_KEY_BYTES: Final = 16

#: Every reason code :class:`Rejected` can carry (stable: stats and logs use them).
REASONS: Final = (
    "too_large",            # datagram longer than max_bytes
    "bad_checksum",         # no key configured and the CRC-32 trailer is wrong or missing
    "not_msgpack",          # not one well-formed msgpack object within the limits
    "schema",               # wrong/missing/extra keys, wrong types or lengths
    "non_finite",           # NaN or infinity
    "not_unit_quaternion",  # | ‖q‖ − 1 | > 1e-3
    "out_of_bounds",        # physically absurd value
    "bad_version",          # unknown protocol version
    "bad_type",             # unknown message type
    "unexpected_type",      # known type, but not the one this receiver takes
    "missing_mac",          # a key is configured; the datagram is body || CRC (no tag)
    "bad_mac",              # tag present but wrong (forged, corrupted or other key)
    "unexpected_mac",       # no key configured here but the datagram carries a tag
    "stale",                # sequence number older than the newest accepted
    "duplicate",            # sequence number already accepted
    "old_session",          # a session of this sender that was already replaced
    "unconfirmed_session",  # a new session that does not echo ours (replay/forgery/restart)
    "unconfirmed",          # (key, slave) the current session, but it does not echo ours
    "unknown_sender",       # sender id other than the one this endpoint accepts
    "unknown_sensor",       # (v4) a scan chunk naming a sensor description not received
    "internal",             # decode raised something else (a bug; never seen in tests)
)

_HEADER_KEYS: Final = frozenset({"v", "t", "id", "ss", "n", "ts", "ec", "eh", "es", "p"})
#: Wire keys of a Reference payload → dataclass field.
REFERENCE_KEYS: Final = {
    "x": "xi_v", "xd": "xi_dot_v", "q": "q_v", "qy": "q_vpsi",
    "c": "command", "cn": "command_counter", "pl": "pilot",
    "cm": "control", "f": "F_u",  # wire v2
}
#: Wire keys of a StateReport payload → dataclass field.
STATE_KEYS: Final = {
    "x": "xi_r", "xd": "xi_dot_r", "q": "q_r", "w": "omega_r", "rw": "rotor_speeds_rad_s",
    "md": "mode", "fs": "failsafe", "ar": "armed", "lh": "loop_hz",
    "pe": "period_error_p99_ms", "ov": "overruns", "ra": "ref_age_ms",
    "na": "refs_accepted", "nr": "refs_rejected", "ca": "command_ack",
    "cm": "control",  # wire v2
    "cr": "command_result", "cw": "command_reason",  # wire v3
    "po": "playout", "ph": "playout_ms", "lf": "late_fraction",  # wire v5
    "xf": "extrapolated_fraction",
}
#: Wire keys of a ScanChunk payload → dataclass field (wire v4).
SCAN_KEYS: Final = {
    "k": "scan_index", "b": "first_beam", "r": "codes", "ta": "t_first_ns",
    "tb": "t_last_ns", "xa": "x_first", "qa": "q_first", "xb": "x_last", "qb": "q_last",
    "sd": "description_id", "d": "description",
}
#: Wire keys of a scan's sensor description (``d``) → SensorDescription field.
DESCRIPTION_KEYS: Final = {
    "nm": "name", "hz": "rate_hz", "r0": "range_min_m", "r1": "range_max_m",
    "ns": "noise_std_m", "dp": "dropout", "sc": "scanning", "ch": "channels_deg",
    "az": "azimuth_step_deg", "rg": "rangers", "rr": "ranger_max_m",
}
_REF_SET: Final = frozenset(REFERENCE_KEYS)
_STATE_SET: Final = frozenset(STATE_KEYS)
_SCAN_SET: Final = frozenset(SCAN_KEYS)
_DESC_SET: Final = frozenset(DESCRIPTION_KEYS)
_TYPES: Final = {t.value: t for t in MessageType}
_COMMANDS: Final = frozenset(c.value for c in Command)
_MODES: Final = frozenset(m.value for m in Mode)
_RESULTS: Final = frozenset(r.value for r in CommandResult)
_U64: Final = 2**64 - 1

# msgpack limits: far above what a valid message needs, far below what could hurt. A
# bin is only valid as a scan's ranges (v4), an array of 32 only as a sensor's channels.
_UNPACK_LIMITS: Final = {
    "max_str_len": 128,
    "max_bin_len": MAX_DATAGRAM_BYTES,
    "max_array_len": 32,
    "max_map_len": 24,
    "max_ext_len": 0,
}


class Rejected(ValueError):  # noqa: N818 - the name says what happened to the datagram
    """A datagram (or a message about to be sent) failed validation.

    ``reason`` is one of :data:`REASONS` (count it); ``detail`` is a human hint for logs;
    ``mtype`` the datagram's message type when the decoder got as far as reading it.
    """

    def __init__(self, reason: str, detail: str = "",
                 mtype: MessageType | None = None) -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
        self.mtype = mtype


def check_key(key: bytes | None) -> bytes | None:
    """Return ``key`` if usable as a shared HMAC key (None means no authentication)."""
    if key is None:
        return None
    if not isinstance(key, bytes | bytearray):
        raise TypeError(f"HMAC key must be bytes, got {type(key).__name__}")
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(
            f"HMAC key is {len(key)} bytes; use at least {MIN_KEY_BYTES} random bytes "
            "(e.g. `python -c 'import secrets; print(secrets.token_hex(32))'`)"
        )
    return bytes(key)


def mac_tag(key: bytes, body: bytes) -> bytes:
    """The truncated HMAC-SHA256 tag of ``body``."""
    return hmac.digest(key, body, hashlib.sha256)[:TAG_BYTES]


def crc_trailer(body: bytes) -> bytes:
    """The CRC-32 trailer of ``body``: ``zlib.crc32(body)`` as 4 big-endian bytes."""
    return zlib.crc32(body).to_bytes(CRC_BYTES, "big")


def seal(body: bytes, key: bytes | None = None) -> bytes:
    """``body`` with its trailer: the HMAC tag if ``key``, else the CRC-32.

    :func:`encode` uses it; tests and the flooder use it to craft datagrams that pass the
    integrity check and reach the schema and semantic checks.
    """
    return body + (mac_tag(key, body) if key is not None else crc_trailer(body))


# ---------------------------------------------------------------------------------------
# encode
# ---------------------------------------------------------------------------------------
def _reference_wire(r: Reference) -> dict[str, Any]:
    return {
        "x": list(r.xi_v), "xd": list(r.xi_dot_v), "q": list(r.q_v), "qy": list(r.q_vpsi),
        "c": r.command.value, "cn": r.command_counter, "pl": r.pilot,
        "cm": r.control, "f": None if r.F_u is None else list(r.F_u),
    }


def _state_wire(s: StateReport) -> dict[str, Any]:
    return {
        "x": list(s.xi_r), "xd": list(s.xi_dot_r), "q": list(s.q_r), "w": list(s.omega_r),
        "rw": list(s.rotor_speeds_rad_s), "md": s.mode.value, "fs": s.failsafe,
        "ar": s.armed, "lh": s.loop_hz, "pe": s.period_error_p99_ms, "ov": s.overruns,
        "ra": s.ref_age_ms, "na": s.refs_accepted, "nr": s.refs_rejected,
        "ca": s.command_ack, "cm": s.control,
        "cr": s.command_result.value, "cw": s.command_reason,
        "po": s.playout, "ph": None if s.playout_ms is None else round(s.playout_ms),
        "lf": round(s.late_fraction * FRACTION_STEPS),
        "xf": round(s.extrapolated_fraction * FRACTION_STEPS),
    }


def _description_wire(d: SensorDescription) -> dict[str, Any]:
    return {
        "nm": d.name, "hz": d.rate_hz, "r0": d.range_min_m, "r1": d.range_max_m,
        "ns": d.noise_std_m, "dp": d.dropout, "sc": d.scanning, "ch": list(d.channels_deg),
        "az": d.azimuth_step_deg, "rg": _rangers_wire(d.rangers), "rr": d.ranger_max_m,
    }


#: A ranger on the wire (v7): its unit vector as three little-endian float32.
_RANGER: Final = struct.Struct("<3f")


def _rangers_wire(rangers: tuple[tuple[float, ...], ...]) -> bytes:
    """``rg``: one bin of 12 bytes a ranger (the description holds them as float32)."""
    return b"".join(_RANGER.pack(*r) for r in rangers)


def _scan_wire(c: ScanChunk) -> dict[str, Any]:
    return {
        "k": c.scan_index, "b": c.first_beam, "r": c.codes, "ta": c.t_first_ns,
        "tb": c.t_last_ns, "xa": list(c.x_first), "qa": list(c.q_first),
        "xb": list(c.x_last), "qb": list(c.q_last), "sd": c.description_id,
        "d": None if c.description is None else _description_wire(c.description),
    }


def _payload_wire(p: Reference | StateReport | ScanChunk) -> dict[str, Any]:
    if isinstance(p, Reference):
        return _reference_wire(p)
    if isinstance(p, ScanChunk):
        return _scan_wire(p)
    return _state_wire(p)


def encode(msg: Message, key: bytes | None = None, *,
           max_bytes: int = MAX_DATAGRAM_BYTES) -> bytes:
    """Pack ``msg`` into one datagram (with a tag if ``key``); :class:`Rejected` if invalid."""
    if msg.version != VERSION:
        raise Rejected("bad_version", f"this code speaks version {VERSION}, not {msg.version}")
    reason = check_header(msg.header) or check_payload(msg.payload)
    if reason is not None:
        raise Rejected(reason, f"refusing to send an invalid {type(msg.payload).__name__}")
    h = msg.header
    mtype = message_type(msg.payload)
    payload = _payload_wire(msg.payload)
    wire = {
        "v": VERSION, "t": mtype.value, "id": h.sender, "ss": h.session, "n": h.seq,
        "ts": h.stamp_ns, "ec": h.echo_stamp_ns, "eh": h.echo_hold_ns, "es": h.echo_session,
        "p": payload,
    }
    data = seal(msgpack.packb(wire, use_bin_type=True), key)
    if len(data) > max_bytes:
        raise Rejected("too_large", f"{len(data)} bytes > max {max_bytes}")
    return data


def packed_payload_bytes(payload: Reference | StateReport | ScanChunk) -> int:
    """Bytes of ``payload``'s wire map, packed (the scan chunker sizes its chunks by it)."""
    return len(msgpack.packb(_payload_wire(payload), use_bin_type=True))


def envelope_bytes(sender: str, mtype: MessageType, key: bytes | None) -> int:
    """The most bytes a datagram of type ``mtype`` from ``sender`` adds to its payload
    map: the envelope with every integer at its widest, and the trailer."""
    wide = 2**64 - 1
    wire: dict[str, Any] = {"v": VERSION, "t": mtype.value, "id": sender, "ss": wide,
                            "n": wide, "ts": wide, "ec": wide, "eh": wide, "es": wide, "p": {}}
    return (len(msgpack.packb(wire, use_bin_type=True)) - 1
            + (TAG_BYTES if key is not None else CRC_BYTES))


# ---------------------------------------------------------------------------------------
# decode
# ---------------------------------------------------------------------------------------
def _unpack(body: bytes) -> Any:
    return msgpack.unpackb(body, raw=False, strict_map_key=True, use_list=True,
                           **_UNPACK_LIMITS)


def _parses_whole(data: bytes) -> bool:
    """``data`` is exactly one msgpack map."""
    try:
        return isinstance(_unpack(data), dict)
    except (ValueError, TypeError, msgpack.UnpackException):
        return False


def _is_envelope(data: bytes) -> bool:
    """``data`` is exactly one msgpack map with the envelope's and a payload's key sets."""
    try:
        obj = _unpack(data)
    except (ValueError, TypeError, msgpack.UnpackException):
        return False
    return (type(obj) is dict and obj.keys() == _HEADER_KEYS and type(obj["p"]) is dict
            and obj["p"].keys() in (_REF_SET, _STATE_SET, _SCAN_SET))


def _crc_ok(data: bytes) -> bool:
    """``data`` is ``body || crc`` with the right CRC-32 of ``body``."""
    return len(data) >= CRC_BYTES and data[-CRC_BYTES:] == crc_trailer(data[:-CRC_BYTES])


def _keyless_datagram(data: bytes) -> bool:
    """``data`` looks like what a sender without a key sends: a map, then its CRC."""
    return _crc_ok(data) and _parses_whole(data[:-CRC_BYTES])


def _keyed_datagram(data: bytes) -> bool:
    """``data`` looks like what a sender with a key sends: an envelope, then 16 bytes.

    The whole key schema is asked for, not just a map: nothing vouches for the 16 bytes,
    and a corrupted keyless datagram can split into a map and 16 bytes by chance (a
    payload map length one too small leaves ``"pl": "scripted"`` and the CRC behind).
    """
    return len(data) > TAG_BYTES and _is_envelope(data[:-TAG_BYTES])


def _checksum_detail(data: bytes) -> str:
    if len(data) < CRC_BYTES:
        return f"{len(data)} bytes, shorter than the CRC-32 trailer"
    if _parses_whole(data):
        return "a bare msgpack map without the CRC-32 trailer (a sender running old code?)"
    return "CRC-32 mismatch (corrupted in transit?)"


def _schema(detail: str) -> Rejected:
    return Rejected("schema", detail)


def _floats(v: Any, n: int, name: str) -> tuple[float, ...]:
    if type(v) is not list or len(v) != n or any(type(x) is not float for x in v):
        raise _schema(f"{name} must be a list of {n} floats")
    return tuple(v)


def _float(v: Any, name: str) -> float:
    if type(v) is not float:
        raise _schema(f"{name} must be a float")
    return v


def _uint(v: Any, name: str) -> int:
    if type(v) is not int or not 0 <= v <= _U64:
        raise _schema(f"{name} must be an unsigned integer")
    return v


def _str(v: Any, name: str) -> str:
    if type(v) is not str:
        raise _schema(f"{name} must be a string")
    return v


def _bool(v: Any, name: str) -> bool:
    if type(v) is not bool:
        raise _schema(f"{name} must be a bool")
    return v


def _description(d: Any) -> SensorDescription:
    if type(d) is not dict or d.keys() != _DESC_SET:
        raise _schema("sensor description keys differ from the schema")
    ch, rg = d["ch"], d["rg"]
    if type(ch) is not list or any(type(x) is not float for x in ch):
        raise _schema("channels must be a list of floats")
    if (type(rg) is not bytes or len(rg) % _RANGER.size
            or len(rg) > MAX_RANGERS * _RANGER.size):
        raise _schema(f"rangers must be a bin of at most {MAX_RANGERS} float32 triples")
    return SensorDescription(
        name=_str(d["nm"], "sensor name"), rate_hz=_float(d["hz"], "rate"),
        range_min_m=_float(d["r0"], "range_min"), range_max_m=_float(d["r1"], "range_max"),
        noise_std_m=_float(d["ns"], "noise"), dropout=_float(d["dp"], "dropout"),
        scanning=_bool(d["sc"], "scanning"), channels_deg=tuple(ch),
        azimuth_step_deg=_float(d["az"], "azimuth step"),
        rangers=tuple(_RANGER.unpack_from(rg, i) for i in range(0, len(rg), _RANGER.size)),
        ranger_max_m=_float(d["rr"], "ranger_max"),
    )


def _scan(p: dict[str, Any]) -> ScanChunk:
    if p.keys() != _SCAN_SET:
        raise _schema("scan payload keys differ from the schema")
    if type(p["r"]) is not bytes:
        raise _schema("ranges must be a bin")
    return ScanChunk(
        scan_index=_uint(p["k"], "scan index"), first_beam=_uint(p["b"], "first beam"),
        codes=p["r"], t_first_ns=_uint(p["ta"], "first beam time"),
        t_last_ns=_uint(p["tb"], "last beam time"),
        x_first=_floats(p["xa"], 3, "first position"),
        q_first=_floats(p["qa"], 4, "first attitude"),
        x_last=_floats(p["xb"], 3, "last position"),
        q_last=_floats(p["qb"], 4, "last attitude"),
        description_id=_uint(p["sd"], "description id"),
        description=None if p["d"] is None else _description(p["d"]),
    )


def _reference(p: dict[str, Any]) -> Reference:
    if p.keys() != _REF_SET:
        raise _schema("reference payload keys differ from the schema")
    c = _str(p["c"], "command")
    if c not in _COMMANDS:
        raise _schema(f"unknown command {c[:16]!r}")
    return Reference(
        xi_v=_floats(p["x"], 3, "xi_v"), xi_dot_v=_floats(p["xd"], 3, "xi_dot_v"),
        q_v=_floats(p["q"], 4, "q_v"), q_vpsi=_floats(p["qy"], 4, "q_vpsi"),
        command=Command(c), command_counter=_uint(p["cn"], "command_counter"),
        pilot=_str(p["pl"], "pilot"), control=_str(p["cm"], "control"),
        F_u=None if p["f"] is None else _floats(p["f"], 3, "F_u"),
    )


def _state(p: dict[str, Any]) -> StateReport:
    if p.keys() != _STATE_SET:
        raise _schema("state payload keys differ from the schema")
    md = _str(p["md"], "mode")
    if md not in _MODES:
        raise _schema(f"unknown mode {md[:16]!r}")
    if type(p["ar"]) is not bool:
        raise _schema("armed must be a bool")
    cr = _str(p["cr"], "command_result")
    if cr not in _RESULTS:
        raise _schema(f"unknown command result {cr[:16]!r}")
    ra, ph = p["ra"], p["ph"]
    return StateReport(
        xi_r=_floats(p["x"], 3, "xi_r"), xi_dot_r=_floats(p["xd"], 3, "xi_dot_r"),
        q_r=_floats(p["q"], 4, "q_r"), omega_r=_floats(p["w"], 3, "omega_r"),
        rotor_speeds_rad_s=_floats(p["rw"], 4, "rotor_speeds_rad_s"),
        mode=Mode(md), failsafe=_str(p["fs"], "failsafe"), armed=p["ar"],
        loop_hz=_float(p["lh"], "loop_hz"),
        period_error_p99_ms=_float(p["pe"], "period_error_p99_ms"),
        overruns=_uint(p["ov"], "overruns"),
        ref_age_ms=None if ra is None else _float(ra, "ref_age_ms"),
        refs_accepted=_uint(p["na"], "refs_accepted"),
        refs_rejected=_uint(p["nr"], "refs_rejected"),
        command_ack=_uint(p["ca"], "command_ack"), control=_str(p["cm"], "control"),
        command_result=CommandResult(cr), command_reason=_str(p["cw"], "command_reason"),
        playout=_str(p["po"], "playout"),
        playout_ms=None if ph is None else float(_uint(ph, "playout_ms")),
        late_fraction=_uint(p["lf"], "late_fraction") / FRACTION_STEPS,
        extrapolated_fraction=_uint(p["xf"], "extrapolated_fraction") / FRACTION_STEPS,
    )


def decode(data: bytes, key: bytes | None = None, *, max_bytes: int = MAX_DATAGRAM_BYTES,
           expect: MessageType | frozenset[MessageType] | None = None) -> Message:
    """Validate one datagram and return its :class:`Message`, or raise :class:`Rejected`.

    ``key``: the shared HMAC key; when given, a datagram without a valid tag is rejected
    ("missing_mac" if it is a keyless sender's ``body || crc``, else "bad_mac"); without
    it, a datagram without a valid CRC-32 trailer is ("unexpected_mac" if it is a keyed
    sender's ``body || tag``, else "bad_checksum").
    ``expect``: the message type (or types) this receiver takes ("unexpected_type"
    otherwise).
    """
    if not isinstance(data, bytes):
        data = bytes(data)
    if len(data) > max_bytes:
        raise Rejected("too_large", f"{len(data)} bytes > max {max_bytes}")
    if key is not None:
        body, tag = data[:-TAG_BYTES], data[-TAG_BYTES:]
        if len(data) <= TAG_BYTES or not hmac.compare_digest(tag, mac_tag(key, body)):
            if _keyless_datagram(data):
                raise Rejected("missing_mac", "the sender has no HMAC key; give it the same key")
            raise Rejected("bad_mac")
    else:
        body = data[:-CRC_BYTES]
        if not _crc_ok(data):
            if _keyed_datagram(data):
                raise Rejected("unexpected_mac", "the sender uses an HMAC key; configure it here")
            raise Rejected("bad_checksum", _checksum_detail(data))
    try:
        obj = _unpack(body)
    except msgpack.ExtraData:
        raise Rejected("not_msgpack", "trailing bytes") from None
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise Rejected("not_msgpack", type(exc).__name__) from None
    if type(obj) is not dict:
        raise _schema("datagram is not a map")
    v = obj.get("v")
    if type(v) is not int:
        raise _schema("version missing")
    if v != VERSION:
        hint = (f" (a peer from before {VERSION_ADDED.get(v + 1, 'this version')}: update it)"
                if v < VERSION else " (a newer peer: update this side)")
        raise Rejected("bad_version", f"got {v}, this code speaks {VERSION}{hint}")
    t = obj.get("t")
    mtype = _TYPES.get(t) if type(t) is str else None
    if mtype is None:
        raise Rejected("bad_type", repr(t)[:24])
    wanted = (expect,) if isinstance(expect, MessageType) else expect
    if wanted is not None and mtype not in wanted:
        raise Rejected("unexpected_type", f"got {mtype.value}, want "
                       f"{' or '.join(sorted(w.value for w in wanted))}", mtype)
    try:
        return _message(obj, mtype)
    except Rejected as exc:
        exc.mtype = mtype
        raise


def _message(obj: dict[str, Any], mtype: MessageType) -> Message:
    """The envelope and payload of a parsed body of known type ``mtype``."""
    if obj.keys() != _HEADER_KEYS:
        raise _schema("envelope keys differ from the schema")
    header = Header(
        sender=_str(obj["id"], "sender"), session=_uint(obj["ss"], "session"),
        seq=_uint(obj["n"], "seq"), stamp_ns=_uint(obj["ts"], "stamp"),
        echo_stamp_ns=_uint(obj["ec"], "echo stamp"), echo_hold_ns=_uint(obj["eh"], "hold"),
        echo_session=_uint(obj["es"], "echo session"),
    )
    p = obj["p"]
    if type(p) is not dict:
        raise _schema("payload is not a map")
    payload = (_reference(p) if mtype is MessageType.REFERENCE
               else _state(p) if mtype is MessageType.STATE else _scan(p))
    reason = check_header(header) or check_payload(payload)
    if reason is not None:
        raise Rejected(reason)
    return Message(header=header, payload=payload)
