"""Structure-aware mutations of valid messages, each with the reason it must be refused.

Every case starts from a valid wire map of :mod:`lab.netlab.fuzz_wire` (made by the
codec's own encoder) and breaks one thing, then is packed and given the trailer of the
receiver's configuration (the CRC-32, or the HMAC tag: the fuzzer is given the key) —
or breaks the framing itself. A :class:`Case` carries the reasons it was *designed* to
be rejected under (PROTOCOL.md §8); :mod:`lab.netlab.fuzz` checks the decoder agrees.

**Nothing here may steer the drone.** Under each mutation lies a *net*, an envelope a
receiver refuses even when the mutation does nothing (a decoder that lets a NaN
through still refuses the datagram, and the campaign sees the count move from
``non_finite`` to the net's reason):

* ``unknown_sender``: a sender id the receiver does not accept (``fuzz-XXXX``);
* ``other_session``: the receiver's own peer id (``master`` at the slave, ``slave`` at the
  master) in a session it does not hold, echoing a session that is not the receiver's:
  a replay from another session, ``unconfirmed_session``;
* ``stale``: the peer's genuine session (read off the receiver's log by the campaign)
  with a sequence number at most ``stale_floor``, far below the newest accepted
  (more than the 64-wide window), so ``stale`` however long the campaign runs.

At the master the ``scan`` family (wire v4) breaks a valid scan chunk of the encoder's
(ranges, poses, stamps, ids, its sensor description), under the unknown-sender or the
other-session net only: in the genuine session the scans' own sequence stream would
take it. So ``unknown_sensor`` (a well-formed chunk of the genuine session naming no
description) is not made either. At the slave, a valid scan is one of the
``unexpected_type`` cases.

``old_session`` and ``unconfirmed`` are not made: the first needs the receiver to have
replaced a session (only a message that echoes its session does that, and that one would
be used), the second needs a message of the current session ahead of the genuine peer's
sequence (which would make the peer's next ones stale). ``duplicate`` needs the exact
sequence numbers the peer just used; the replay test of tests/robustness makes those.

Why own mutators and not hypothesis strategies: the live campaigns need a seeded stream
of 200 k datagrams at 8 k/s from a separate process, each with a predicted reason;
hypothesis draws an example in about a millisecond and shrinks failures in-process,
which is what the unit tests of these mutators use it for (tests/robustness).
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import msgpack

from common.link.codec import CRC_BYTES, TAG_BYTES, crc_trailer, mac_tag, seal
from common.link.protocol import RECEIVED_TYPES, MessageType
from lab.netlab.flood import DEFAULT_KINDS as FLOOD_KINDS
from lab.netlab.flood import Mutator as FloodMutator
from lab.netlab.fuzz_wire import PayloadModel, WireModel

NETS: Final = ("unknown_sender", "other_session", "stale")
NET_REASON: Final = {"unknown_sender": "unknown_sender", "other_session": "unconfirmed_session",
                     "stale": "stale"}
_MAX_U64: Final = 2**64 - 1
#: Sender ids that are valid on the wire (1-16 of A-Z a-z 0-9 _ . -) but not a peer's.
_OTHER_IDS: Final = ("fuzz-0000", "Master", "SLAVE", "drone1", "m", "x" * 16, "master_", "_")
#: Sender ids the schema refuses.
_BAD_IDS: Final = ("", "x" * 17, "mas ter", "master\n", "mästerr", "slave!", "a/b")


@dataclass(frozen=True)
class Case:
    """One hostile datagram: its family, its bytes and the reasons it must get."""

    family: str
    datagram: bytes
    expected: frozenset[str]


def _copy(obj: Any) -> Any:
    """A copy of a wire map's maps and arrays (its scalars are immutable): what
    ``copy.deepcopy`` gives, at a sixth of its cost."""
    if isinstance(obj, dict):
        return {k: _copy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_copy(v) for v in obj]
    return obj


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


class CaseMaker:
    """Seeded maker of :class:`Case` for one receiver.

    ``receives``: the type the receiver takes (ref at the slave); ``peer_id``: the one
    sender it accepts; ``key``: its HMAC key (None: CRC-32); ``peer_session`` and
    ``stale_floor``: the genuine peer's session and a sequence number at most which
    is stale there (both None: the ``stale`` net is not used); ``avoid_echo``: the
    receiver's own session, never echoed (a message that echoes it may switch sessions).
    """

    def __init__(self, model: WireModel, *, receives: MessageType, peer_id: str,
                 key: bytes | None, seed: int = 0, peer_session: int | None = None,
                 stale_floor: int | None = None, avoid_echo: int | None = None,
                 families: tuple[str, ...] | None = None) -> None:
        self.w = model
        self.receives = receives
        #: the types this receiver does not take (unexpected_type): a state or a scan
        #: at the slave, a reference at the master
        self.others = tuple(t for t in MessageType if t not in RECEIVED_TYPES[receives])
        self.takes_scans = MessageType.SCAN in RECEIVED_TYPES[receives] and bool(model.scans)
        # a bin is the parser's refusal while no bin is valid, else a type error (v4: a
        # scan's ranges are a bin)
        self._bin = "not_msgpack" if model.limits["max_bin_len"] == 0 else "schema"
        self.peer_id = peer_id
        self.key = key
        self.rng = random.Random(seed)
        self.peer_session = peer_session
        self.stale_floor = stale_floor
        self.avoid_echo = avoid_echo
        self.nets = NETS if peer_session is not None and (stale_floor or 0) >= 1 \
            else NETS[:2]
        self._trunc_i = 0
        self._flip_j = 0
        self._flood = FloodMutator(seed, kinds=FLOOD_KINDS, key=key)
        self.families: dict[str, Callable[[], Case]] = {
            "net": self._net_only, "float_hostile": self._float_hostile,
            "float_type": self._float_type, "array_length": self._array_length,
            "nesting": self._nesting, "quaternion": self._quaternion,
            "string": self._string, "uint": self._uint, "bool": self._bool,
            "payload_keys": self._payload_keys, "envelope_keys": self._envelope_keys,
            "version": self._version, "type": self._type, "sender": self._sender,
            "sequence": self._sequence, "other_session": self._other_session,
            "body": self._body, "truncate_body": self._truncate_body,
            "truncate_datagram": self._truncate_datagram, "bitflip": self._bitflip,
            "trailer": self._trailer, "too_large": self._too_large, "flood": self._flood_case,
            "scan": self._scan,
        }
        if not self.takes_scans:  # (the slave takes no scans: they are its type family's)
            del self.families["scan"]
        if not model.payloads[receives].bools:  # (a reference has no bool field)
            del self.families["bool"]
        if families is not None:
            unknown = set(families) - set(self.families)
            if unknown:
                raise ValueError(f"fuzz families must be among {', '.join(self.families)}, "
                                 f"got {sorted(unknown)}")
            self.families = {k: v for k, v in self.families.items() if k in families}
        self._names = list(self.families)

    # -- the valid starting point --------------------------------------------------------
    def _echo(self) -> int:
        while True:
            es = self.rng.choice((0, 1, _MAX_U64, self.rng.getrandbits(64)))
            if es != self.avoid_echo:
                return es

    def envelope(self, net: str | None = None, mtype: MessageType | None = None
                 ) -> tuple[dict[str, Any], str]:
        """A valid wire map of type ``mtype`` (default: what the receiver takes) under a
        net (random if None); (map, net)."""
        r = self.rng
        net = net or r.choice(self.nets)
        if mtype is MessageType.SCAN:  # (no float model: the encoder's two scans as they are)
            p = _copy(r.choice(self.w.scans))
            pm = None
        else:
            pm = self.w.payloads[mtype or self.receives]
            p = _copy(r.choice((pm.base_wire, pm.present_wire)))
        # vary the valid values (within the bounds, unit quaternions)
        for slot in pm.floats if pm is not None else ():
            if not slot.quaternion and slot.upper is not None and slot.lower is not None \
                    and isinstance(p[slot.key], list):
                p[slot.key][slot.index] = r.uniform(max(slot.lower, -2.0), min(slot.upper, 2.0))
        session = r.getrandbits(64) | 1
        seq = r.randrange(1, 2**40)
        sender = self.peer_id
        if net == "unknown_sender":
            sender = f"fuzz-{r.randrange(16**4):04x}"
        elif net == "other_session":
            while session == self.peer_session:
                session = r.getrandbits(64) | 1
        else:
            assert self.peer_session is not None and self.stale_floor is not None
            session, seq = self.peer_session, r.randrange(1, self.stale_floor + 1)
        m = {"v": self.w.version, "t": (mtype or self.receives).value, "id": sender,
             "ss": session, "n": seq, "ts": r.getrandbits(63), "ec": r.getrandbits(63),
             "eh": r.randrange(10**7), "es": self._echo(), "p": p}
        # the envelope keys in the order the wire model read them (a key added to the
        # wire keeps the encoder's value)
        return {k: m[k] if k in m else _copy(self.w.envelope_template[k])
                for k in self.w.envelope_keys}, net

    def _sealed(self, family: str, m: Any, expected: set[str] | str) -> Case:
        data = seal(_pack(m), self.key)
        exp = {expected} if isinstance(expected, str) else set(expected)
        if len(data) > self.w.max_datagram_bytes:
            exp = {"too_large"}
        return Case(family, data, frozenset(exp))

    def _payload(self) -> tuple[dict[str, Any], PayloadModel]:
        m, _ = self.envelope()
        return m, self.w.payloads[self.receives]

    # -- the families --------------------------------------------------------------------
    def _net_only(self) -> Case:
        m, net = self.envelope()
        return self._sealed("net", m, NET_REASON[net])

    def _float_hostile(self) -> Case:
        m, pm = self._payload()
        slot = self.rng.choice(pm.floats)
        value, reason = self.rng.choice([(x, r) for x, r in slot.verdicts.items() if r])
        if slot.index is None:
            m["p"][slot.key] = value
        else:
            if not isinstance(m["p"][slot.key], list):  # nil in this base: the present one
                m["p"][slot.key] = list(pm.present_wire[slot.key])
            m["p"][slot.key][slot.index] = value
        return self._sealed("float_hostile", m, reason)

    def _float_type(self) -> Case:
        m, pm = self._payload()
        slot = self.rng.choice(pm.floats)
        bad = [0, 1, -1, "1.0", True, False, [], {}, [1.0], b"\x00"]
        if slot.index is not None or slot.key not in pm.nilable:
            bad.append(None)
        value = self.rng.choice(bad)
        if slot.index is None:
            m["p"][slot.key] = value
        else:
            if not isinstance(m["p"][slot.key], list):
                m["p"][slot.key] = list(pm.present_wire[slot.key])
            m["p"][slot.key][slot.index] = value
        return self._sealed("float_type", m, self._bin if isinstance(value, bytes)
                            else "schema")

    def _arrays(self, pm: PayloadModel) -> list[str]:
        return sorted({s.key for s in pm.floats if s.index is not None})

    def _array_length(self) -> Case:
        m, pm = self._payload()
        key = self.rng.choice(self._arrays(pm))
        n = len(pm.present_wire[key])
        limit = self.w.limits["max_array_len"]
        length = self.rng.choice((0, n - 1, n + 1, limit, limit + 1, 64, 200))
        m["p"][key] = [0.0] * length
        return self._sealed("array_length", m,
                            "not_msgpack" if length > limit else "schema")

    def _nesting(self) -> Case:
        m, pm = self._payload()
        depth = self.rng.choice((1, 2, 8, 64, 400))
        value: Any = 0.0
        for _ in range(depth):
            value = [value] if self.rng.random() < 0.7 else {"k": value}
        target = self.rng.choice([*self._arrays(pm), "p"])
        if target == "p":
            m["p"][self.rng.choice(list(m["p"]))] = value
        else:
            if not isinstance(m["p"][target], list):
                m["p"][target] = list(pm.present_wire[target])
            m["p"][target][self.rng.randrange(len(m["p"][target]))] = value
        return self._sealed("nesting", m, "schema")

    def _quaternion(self) -> Case:
        m, pm = self._payload()
        key = self.rng.choice(sorted({s.key for s in pm.floats if s.quaternion}))
        q = m["p"][key]
        m["p"][key] = self.rng.choice(([0.0] * 4, [1.0] * 4, [1.01 * x for x in q],
                                       [(1 + 2e-3) * x for x in q], [0.99 * x for x in q]))
        return self._sealed("quaternion", m, "not_unit_quaternion")

    def _string(self) -> Case:
        m, pm = self._payload()
        key = self.rng.choice(sorted(pm.strings))
        refused = [(s, r) for s, r in pm.strings[key].items() if r]
        value: Any
        r = self.rng.random()
        if r < 0.5 and refused:
            value, reason = self.rng.choice(refused)
        elif r < 0.6:
            value, reason = "x" * (self.w.limits["max_str_len"] + 1), "not_msgpack"
        elif r < 0.7:
            value, reason = b"ok", self._bin  # bin: the parser's refusal, or a type error
        else:
            value, reason = self.rng.choice((1, None, True, [], 1.5, {"s": "ok"})), "schema"
        m["p"][key] = value
        return self._sealed("string", m, reason)

    def _uint(self) -> Case:
        m, pm = self._payload()
        keys = [("p", k) for k in sorted(pm.uints)] + [("", k) for k in self.w.header_uints]
        where, key = self.rng.choice(keys)
        holder = m["p"] if where else m
        refused = [(x, r) for x, r in pm.uints.get(key, {}).items() if r] if where else []
        value: Any
        if key == "ss" and not where and self.rng.random() < 0.3:
            value, reason = 0, "schema"  # session 0
        elif refused and self.rng.random() < 0.4:
            value, reason = self.rng.choice(refused)
        else:  # nil is no fault where the key may be nil (the playout's H, wire v5)
            value = self.rng.choice((-1, -(2**63), 1.0, "1", True, [], {"n": 1})
                                    if where and key in pm.nilable else
                                    (-1, -(2**63), 1.0, "1", None, True, [], {"n": 1}))
            reason = "schema"
        holder[key] = value
        return self._sealed("uint", m, reason)

    def _bool(self) -> Case:
        m, pm = self._payload()
        m["p"][self.rng.choice(sorted(pm.bools))] = self.rng.choice((1, 0, None, "true", 1.0))
        return self._sealed("bool", m, "schema")

    def _payload_keys(self) -> Case:
        m, _ = self._payload()
        r = self.rng.random()
        if r < 0.35:
            del m["p"][self.rng.choice(list(m["p"]))]
            reason = "schema"
        elif r < 0.6:
            m["p"][self.rng.choice(("extra", "X", "x ", "pp", "v"))] = 0.0
            reason = "schema"
        elif r < 0.8:
            m["p"] = self.rng.choice(([], "p", 0, None, True, 1.5, [m["p"]]))
            reason = "schema"
        else:  # more entries than the parser takes
            m["p"] = {f"k{i}": 0 for i in range(self.w.limits["max_map_len"] + 1)}
            reason = "not_msgpack"
        return self._sealed("payload_keys", m, reason)

    def _envelope_keys(self) -> Case:
        m, _ = self._payload()
        if self.rng.random() < 0.5:
            key = self.rng.choice(list(m))
            del m[key]
            reason = {"v": "schema", "t": "bad_type"}.get(key, "schema")
        else:
            m[self.rng.choice(("extra", "V", "pp", "sig"))] = self.rng.choice((0, "x", None))
            reason = "schema"
        return self._sealed("envelope_keys", m, reason)

    def _version(self) -> Case:
        m, _ = self._payload()
        v = self.w.version
        if self.rng.random() < 0.6:
            m["v"] = self.rng.choice((v - 1, v + 1, 0, 1, 3, 255, 2**32, 2**63, _MAX_U64, -1,
                                      -(2**63)))
            if m["v"] == v:
                m["v"] = v + 1
            reason = "bad_version"
        else:
            m["v"] = self.rng.choice((str(v), float(v), None, True, [v], {"v": v}))
            reason = "schema"
        return self._sealed("version", m, reason)

    def _type(self) -> Case:
        if self.rng.random() < 0.4:  # a valid message of the type this side sends
            m, _ = self.envelope(mtype=self.rng.choice(self.others))
            return self._sealed("type", m, "unexpected_type")
        m, _ = self._payload()
        m["t"] = self.rng.choice(("", "REF", "States", "cmd", 1, None, 1.5, ["ref"], "x" * 40))
        return self._sealed("type", m, "bad_type")

    def _sender(self) -> Case:
        m, _ = self.envelope(self.rng.choice([n for n in self.nets if n != "unknown_sender"]))
        r = self.rng.random()
        if r < 0.4:
            m["id"] = self.rng.choice([i for i in _OTHER_IDS if i != self.peer_id])
            reason = "unknown_sender"
        elif r < 0.8:
            m["id"] = self.rng.choice((*_BAD_IDS, 7, None, True, ["master"], 1.5))
            reason = "schema"
        else:
            m["id"] = self.peer_id.encode()  # bin: the parser's refusal, or a type error
            reason = self._bin
        return self._sealed("sender", m, reason)

    def _sequence(self) -> Case:
        """Sequence games in the genuine session (stale), else in another one."""
        if "stale" in self.nets:
            m, _ = self.envelope("stale")
            assert self.stale_floor is not None
            m["n"] = self.rng.choice((0, 1, 2, self.stale_floor))
            return self._sealed("sequence", m, "stale")
        m, _ = self.envelope("other_session")
        m["n"] = self.rng.choice((0, 1, _MAX_U64, 2**63))
        return self._sealed("sequence", m, "unconfirmed_session")

    def _other_session(self) -> Case:
        """A replay from another session of the peer: any sequence number, any echo but
        the receiver's own session."""
        m, _ = self.envelope("other_session")
        m["n"] = self.rng.choice((1, 2, _MAX_U64, self.rng.getrandbits(64)))
        m["ss"] = self.rng.choice((1, _MAX_U64, m["ss"]))
        if m["ss"] == self.peer_session:
            m["ss"] ^= 2
        return self._sealed("other_session", m, "unconfirmed_session")

    def _body(self) -> Case:
        m, _ = self._payload()
        r = self.rng.random()
        if r < 0.3:
            return self._sealed("body", self.rng.choice(([m], 7, "x", None, 1.5, [])), "schema")
        body = _pack(m)
        if r < 0.5:
            body = body + body  # two messages in one datagram
        elif r < 0.7:
            body = body + self.rng.randbytes(self.rng.randint(1, 16))  # trailing bytes
        elif r < 0.8:
            body = _pack({1: 2, **m})[:]  # a non-string key
        elif r < 0.9:
            body = b"\x81\xa1v" + b"\xd4\x01\x00"  # an ext value
        else:
            body = b"\x91" * 1200 + b"\x00"  # nesting beyond the parser's stack
        data = seal(body, self.key)
        exp = "too_large" if len(data) > self.w.max_datagram_bytes else "not_msgpack"
        return Case("body", data, frozenset({exp}))

    def _truncate_body(self) -> Case:
        """The body cut at every byte in turn (a new cut each call), with a valid trailer."""
        m, _ = self._payload()
        body = _pack(m)
        i = self._trunc_i % len(body)
        self._trunc_i += 1
        reason = "bad_mac" if (i == 0 and self.key is not None) else "not_msgpack"
        return Case("truncate_body", seal(body[:i], self.key), frozenset({reason}))

    def _truncate_datagram(self) -> Case:
        """The sealed datagram cut at every byte in turn: the trailer no longer fits."""
        m, _ = self._payload()
        data = seal(_pack(m), self.key)
        i = self._trunc_i % len(data)
        self._trunc_i += 1
        return Case("truncate_datagram", data[:i],
                    frozenset({"bad_mac" if self.key else "bad_checksum"}))

    def _bitflip(self) -> Case:
        """Every bit of a sealed datagram flipped in turn (one per call)."""
        m, _ = self._payload()
        data = bytearray(seal(_pack(m), self.key))
        j = self._flip_j % (8 * len(data))
        self._flip_j += 1
        data[j // 8] ^= 1 << (j % 8)
        return Case("bitflip", bytes(data),
                    frozenset({"bad_mac" if self.key else "bad_checksum"}))

    def _trailer(self) -> Case:
        """The trailer of the other configuration, of another key, or none at all."""
        m, _ = self._payload()
        body = _pack(m)
        other_key = self.rng.randbytes(32)
        r = self.rng.random()
        if self.key is not None:
            if r < 0.4:
                return Case("trailer", body + crc_trailer(body), frozenset({"missing_mac"}))
            if r < 0.7:
                return Case("trailer", body + mac_tag(other_key, body), frozenset({"bad_mac"}))
            return Case("trailer", body + self.rng.randbytes(self.rng.choice((0, 4, 8, 15))),
                        frozenset({"bad_mac"}))
        if r < 0.5:
            return Case("trailer", body + mac_tag(other_key, body),
                        frozenset({"unexpected_mac"}))
        wrong = bytes(b ^ 0xFF for b in crc_trailer(body))
        return Case("trailer", body + self.rng.choice((b"", wrong, wrong[:2])),
                    frozenset({"bad_checksum"}))

    def _too_large(self) -> Case:
        m, pm = self._payload()
        limit = self.w.max_datagram_bytes
        if self.rng.random() < 0.5:
            data = seal(_pack(m), self.key)
            data += self.rng.randbytes(limit + 1 - len(data) + self.rng.randrange(64))
        else:  # a huge array, validly sealed
            m["p"][self.rng.choice(self._arrays(pm))] = [1.0] * self.rng.randint(120, 2000)
            data = seal(_pack(m), self.key)
        return Case("too_large", data, frozenset({"too_large"}))

    def _flood_case(self) -> Case:
        """The byte-level flooder's datagrams (random bytes, byte mutations, splices; its
        sender ``fuzz-0000`` is the unknown-sender net): refused, for any reason but
        the ones that need the peer's own id."""
        _, data = self._flood.next()
        return Case("flood", data, frozenset(r for r in self.w.reasons if r not in (
            "stale", "duplicate", "old_session", "unconfirmed_session", "unconfirmed",
            "unknown_sensor", "internal")))

    def _scan(self) -> Case:
        """A scan chunk (v4) with one thing broken, or none: under the unknown-sender or
        other-session net only (in the genuine session the scans' own sequence stream
        would take it, PROTOCOL.md §5)."""
        m, net = self.envelope(self.rng.choice(("unknown_sender", "other_session")),
                               mtype=MessageType.SCAN)
        p, r = m["p"], self.rng
        nan_or_inf = r.choice((math.nan, math.inf, -math.inf))
        broken: list[tuple[Callable[[], None], str]] = [
            (lambda: None, NET_REASON[net]),
            (lambda: p.__setitem__("r", p["r"][:-1]), "schema"),            # odd length
            (lambda: p.__setitem__("r", b""), "schema"),                    # no beam
            (lambda: p.__setitem__("r", list(p["r"][:4])), "schema"),       # not a bin
            (lambda: p["xa"].__setitem__(r.randrange(3), nan_or_inf), "non_finite"),
            (lambda: p.__setitem__("qb", [1.01 * x for x in p["qb"]]), "not_unit_quaternion"),
            (lambda: p["xb"].__setitem__(r.randrange(3), 1e308), "out_of_bounds"),
            (lambda: p.__setitem__("ta", p["tb"] + 1), "out_of_bounds"),
            (lambda: p.__setitem__("sd", 2**32), "out_of_bounds"),
            (lambda: p.__setitem__("b", 40_000), "out_of_bounds"),
            (lambda: p.__setitem__("k", r.choice((-1, 1.0, "7", None))), "schema"),
            (lambda: p.pop(r.choice(sorted(p))), "schema"),
        ]
        if isinstance(p["d"], dict):
            d = p["d"]
            broken += [
                (lambda: d.__setitem__("az", r.choice((0.0, 1e-3, 91.0))), "out_of_bounds"),
                (lambda: d.__setitem__("r1", 70.0), "out_of_bounds"),
                (lambda: d.__setitem__("hz", nan_or_inf), "non_finite"),
                (lambda: d.__setitem__("nm", r.choice(("", "bad name", "x" * 25))), "schema"),
                (lambda: d.__setitem__("sc", r.choice((1, None, "true"))), "schema"),
                (lambda: d.__setitem__("rg", struct.pack("<3f", 2.0, 0.0, 0.0)),
                 "out_of_bounds"),  # not a unit vector (v7: a bin of float32 triples)
                (lambda: p.__setitem__("b", 5), "out_of_bounds"),  # beyond its 5 beams
                (lambda: d.pop(r.choice(sorted(d))), "schema"),
            ]
        else:
            broken.append((lambda: p.__setitem__("d", r.choice(([], 1, "d", {}))), "schema"))
        mutate, reason = r.choice(broken)
        mutate()
        return self._sealed("scan", m, reason)

    # -- the stream ----------------------------------------------------------------------
    def next(self) -> Case:
        """One case from a family drawn uniformly."""
        return self.families[self.rng.choice(self._names)]()


def body_of(datagram: bytes, key: bytes | None) -> bytes:
    """The body of a sealed datagram (its trailer removed)."""
    return datagram[:-(TAG_BYTES if key else CRC_BYTES)]


__all__ = ["NETS", "NET_REASON", "Case", "CaseMaker", "body_of"]
