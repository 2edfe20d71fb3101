"""The wire as the fuzzer sees it, read from ``common.link`` at run time (never hard-coded).

The structure-aware fuzzer (:mod:`lab.netlab.fuzz_cases`) mutates *valid* messages made
by the codec's own encoder. So that it follows the wire when a field, a bound or the
version changes, everything it needs is derived here when it starts:

* the version (:data:`common.link.protocol.VERSION`), the reasons
  (:data:`common.link.codec.REASONS`), the size limit and the parser's msgpack limits;
* the envelope keys and every payload key with the runtime type of its value, read off
  a map the encoder produced (``encode`` → ``msgpack.unpackb``); the wire key ↔ field
  names from :data:`common.link.codec.REFERENCE_KEYS` / :data:`STATE_KEYS`;
* a valid base payload of each type, built from the dataclass fields: the fields with
  no default are filled by the first candidate the encoder takes, the ones whose
  default is ``None`` (nil on the wire) get a present value in a second base, found
  the same way;
* for every float (element), string and integer field, what the encoder's own checks
  say about each hostile value (NaN, ±inf, ±1e308, just beyond the bound, a stretched
  quaternion, an unknown token…): that is the reason a receiver must give, since the
  decoder applies the same checks (PROTOCOL.md §8). The bound of each float is found by
  bisection against the encoder, so a new field or a changed bound is followed.

A float field the encoder lets through at 1e308 is *unbounded*, against PROTOCOL.md §3
(every value has a range); :meth:`WireModel.unbounded` lists them and a test fails on it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import msgpack

from common.link import codec
from common.link.codec import REASONS, Rejected, encode
from common.link.protocol import (
    MAX_DATAGRAM_BYTES,
    VERSION,
    Header,
    Message,
    MessageType,
    Reference,
    ScanChunk,
    StateReport,
)

#: The parser's msgpack limits (strings, arrays, maps), as the decoder sets them; the
#: values of PROTOCOL.md §3 when the codec does not expose them.
UNPACK_LIMITS: Final[dict[str, int]] = dict(getattr(codec, "_UNPACK_LIMITS", {
    "max_str_len": 128, "max_bin_len": 0, "max_array_len": 8, "max_map_len": 24,
    "max_ext_len": 0}))

#: Candidate values for a required field, tried in order until the encoder takes one.
_REQUIRED_CANDIDATES: Final = ((1.0, 0.0, 0.0, 0.0), (0.25, -0.5, 0.75), (0.0, 0.0, 0.0),
                               (1.0, 0.0, 0.0), 0.5, 1, "ok", True)
#: Candidate present values for a field whose default is None (nil on the wire).
_PRESENT_CANDIDATES: Final = (1.5, (0.5, -0.25, 1.0), (0.5, 0.5, 0.5, 0.5), 1, "ok")
#: Fields present only beside another's value (a cross-field rule of protocol.py): the
#: slave's playout H exists exactly while a playout is applied (wire v5).
_PRESENT_COMPANIONS: Final = {"playout_ms": {"playout": "buffer"}}
#: Hostile strings; the encoder says which of them a field refuses.
_BAD_STRINGS: Final = ("", "not-a-token", "x" * 17, "x" * 25, "x" * 33, "bad token",
                       "bell\x07", "ünï", "none ", "REF")

_PAYLOAD_TYPES: Final = {MessageType.REFERENCE: Reference, MessageType.STATE: StateReport}
_KEYS: Final = {MessageType.REFERENCE: codec.REFERENCE_KEYS,
                MessageType.STATE: codec.STATE_KEYS}


def encoder_verdict(payload_type: type, values: dict[str, Any]) -> str | None:
    """What the sender's own checks say about a payload built from ``values``:
    None (valid), or the reason (a value the dataclass itself refuses, such as an
    unknown command, is "schema", as the decoder says for it)."""
    try:
        p = payload_type(**values)
        encode(Message(Header("fuzz", 1, 1, 0), p))
    except Rejected as exc:
        return exc.reason
    except (ValueError, TypeError):
        return "schema"
    return None


def _fill(payload_type: type) -> dict[str, Any]:
    """Values for the fields of ``payload_type`` that have no default, making a valid
    payload: each starts at the first candidate and moves on to the next when the
    constructor names it as the one that does not fit (``"xi_r must be 3 numbers"``)."""
    names = [f.name for f in dataclasses.fields(payload_type)
             if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    pick = dict.fromkeys(names, 0)
    for _ in range(len(names) * len(_REQUIRED_CANDIDATES) + 1):
        values = {n: _REQUIRED_CANDIDATES[i] for n, i in pick.items()}
        try:
            payload_type(**values)
        except (ValueError, TypeError) as exc:
            culprit = next((n for n in names if str(exc).startswith(n + " ")), None)
            if culprit is None or pick[culprit] + 1 >= len(_REQUIRED_CANDIDATES):
                break
            pick[culprit] += 1
            continue
        if encoder_verdict(payload_type, values) is None:
            return values
        break
    raise RuntimeError(f"fuzz_wire: no candidate values make a valid "
                       f"{payload_type.__name__} (fields {names}); add one to "
                       f"_REQUIRED_CANDIDATES")


@dataclass(frozen=True)
class FloatSlot:
    """One float on the wire: ``key`` (and ``index`` in its array, or None for a scalar)
    and what the encoder says about each hostile value put there."""

    key: str
    index: int | None
    quaternion: bool
    verdicts: dict[float, str | None]
    upper: float | None  # the largest value the encoder takes (None: unbounded)
    lower: float | None  # the smallest (None: unbounded)


@dataclass(frozen=True)
class PayloadModel:
    """One payload type: its wire map (two valid bases), the type of each key."""

    mtype: MessageType
    base_wire: dict[str, Any]         # wire map of the base payload
    present_wire: dict[str, Any]      # the same, every nil-able field given a value
    nilable: frozenset[str]           # keys whose value may be nil
    floats: tuple[FloatSlot, ...]
    strings: dict[str, dict[str, str | None]]   # key -> hostile string -> verdict
    uints: dict[str, dict[int, str | None]]     # key -> hostile integer -> verdict
    bools: frozenset[str]
    base_values: dict[str, Any] = field(repr=False, default_factory=dict)


@dataclass(frozen=True)
class WireModel:
    """Everything the fuzzer knows about the wire, derived from ``common.link``."""

    version: int
    reasons: tuple[str, ...]
    max_datagram_bytes: int
    limits: dict[str, int]
    envelope_keys: tuple[str, ...]
    envelope_template: dict[str, Any]   # a valid envelope (its payload under "p")
    header_uints: tuple[str, ...]
    payloads: dict[MessageType, PayloadModel]
    #: valid scan payload maps (v4): a first chunk with its description, a later one
    scans: tuple[dict[str, Any], ...] = ()

    def unbounded(self) -> list[str]:
        """Float slots the encoder takes at 1e308 or -1e308 (against PROTOCOL.md §3)."""
        return [f"{p.mtype.value}.{s.key}" + ("" if s.index is None else f"[{s.index}]")
                for p in self.payloads.values() for s in p.floats
                if s.upper is None or s.lower is None]


def _wire(payload: Reference | StateReport | ScanChunk) -> dict[str, Any]:
    data = encode(Message(Header("fuzz", 1, 1, 0), payload))
    return msgpack.unpackb(data[:-codec.CRC_BYTES], raw=False)


def _bisect(ok: Callable[[float], bool], lo: float, hi: float) -> float:
    """The largest x in [lo, hi] with ok(x), for ok true at lo > 0 and false at hi:
    halving log x first, then x itself (the bound of a float slot to ~1e-15 relative)."""
    for _ in range(200):
        if hi / 4 > lo:
            mid = math.exp((math.log(lo) + math.log(hi)) / 2)
        else:
            mid = lo + (hi - lo) / 2
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _float_slots(ptype: type, values: dict[str, Any], keys: dict[str, str],
                 wire: dict[str, Any]) -> tuple[FloatSlot, ...]:
    slots: list[FloatSlot] = []
    for key, fname in keys.items():
        v = wire[key]
        if isinstance(v, float):
            idxs: list[int | None] = [None]
        elif isinstance(v, list) and v and all(isinstance(x, float) for x in v):
            idxs = list(range(len(v)))
        else:
            continue

        def put(x: float, idx: int | None, fname: str = fname, v: Any = v) -> str | None:
            new: Any = x if idx is None else tuple(
                x if i == idx else float(e) for i, e in enumerate(v))
            return encoder_verdict(ptype, {**values, fname: new})

        stretched = None if not isinstance(v, list) else encoder_verdict(
            ptype, {**values, fname: tuple(1.01 * float(e) for e in v)})
        quat = stretched == "not_unit_quaternion"
        for idx in idxs:
            def fits(x: float, i: int | None = idx) -> bool:
                return put(x, i) is None

            def fits_neg(x: float, i: int | None = idx) -> bool:
                return put(-x, i) is None

            hostile = (math.nan, math.inf, -math.inf, 1e308, -1e308)
            verdicts = {x: put(x, idx) for x in hostile}
            upper = lower = None
            if not quat:
                if verdicts[1e308] is not None and put(0.0, idx) is None:
                    upper = _bisect(fits, 1e-300, 1e308)
                    beyond = upper * (1 + 1e-9)  # just beyond the bound
                    verdicts[beyond] = put(beyond, idx)
                if verdicts[-1e308] is not None and put(0.0, idx) is None:
                    neg = put(-1e-9, idx)
                    if neg is not None:  # a non-negative value: the bound is 0
                        lower = 0.0
                        verdicts[-1e-9] = neg
                    else:
                        lower = -_bisect(fits_neg, 1e-300, 1e308)
                        beyond = lower * (1 + 1e-9)
                        verdicts[beyond] = put(beyond, idx)
            else:  # a quaternion's elements are bounded by its unit norm
                upper, lower = 1.0, -1.0
            slots.append(FloatSlot(key, idx, quat, verdicts, upper, lower))
    return tuple(slots)


def _payload_model(mtype: MessageType) -> PayloadModel:
    ptype = _PAYLOAD_TYPES[mtype]
    keys = _KEYS[mtype]
    values = _fill(ptype)
    present = dict(values)
    nil_fields = [f.name for f in dataclasses.fields(ptype) if f.default is None]
    for name in nil_fields:
        with_ = _PRESENT_COMPANIONS.get(name, {})
        for cand in _PRESENT_CANDIDATES:
            if encoder_verdict(ptype, {**present, **with_, name: cand}) is None:
                present.update(with_)
                present[name] = cand
                break
    base = ptype(**values)
    pres = ptype(**present)
    wire, pwire = _wire(base)["p"], _wire(pres)["p"]
    inv = {f: k for k, f in keys.items()}
    nilable = frozenset(inv[n] for n in nil_fields if n in inv)
    strings: dict[str, dict[str, str | None]] = {}
    uints: dict[str, dict[int, str | None]] = {}
    bools: set[str] = set()
    for key, fname in keys.items():
        v = pwire[key]
        if isinstance(v, bool):
            bools.add(key)
        elif isinstance(v, int):
            uints[key] = {x: encoder_verdict(ptype, {**present, fname: x})
                          for x in (2**32, 2**63, 2**64 - 1)}
        elif isinstance(v, str):
            strings[key] = {s: encoder_verdict(ptype, {**present, fname: s})
                            for s in _BAD_STRINGS}
    return PayloadModel(mtype, wire, pwire, nilable,
                        _float_slots(ptype, present, keys, pwire), strings, uints,
                        frozenset(bools), base_values=present)


def wire_model() -> WireModel:
    """The wire of the ``common.link`` in this checkout (a few hundred encoder calls)."""
    env = _wire(Reference(**_fill(Reference)))
    header_uints = tuple(k for k, v in env.items()
                         if isinstance(v, int) and not isinstance(v, bool) and k != "v")
    return WireModel(
        version=VERSION, reasons=tuple(REASONS), max_datagram_bytes=MAX_DATAGRAM_BYTES,
        limits=dict(UNPACK_LIMITS), envelope_keys=tuple(env), envelope_template=env,
        header_uints=header_uints,
        payloads={t: _payload_model(t) for t in (MessageType.REFERENCE, MessageType.STATE)},
        scans=_scan_wires())


def _scan_wires() -> tuple[dict[str, Any], ...]:
    """Two valid scan payload maps made by the encoder: a chunk of a 5-ranger sensor
    with its description, and the same without (a later chunk names it by id)."""
    from common.link.scans import description_id, description_of
    from common.world.sensor import PRESETS

    d = description_of(PRESETS["multiranger"])
    first = ScanChunk(7, 0, bytes(range(10)), 10**9, 10**9 + 2 * 10**6, (0.5, 0.2, 1.0),
                      (1.0, 0.0, 0.0, 0.0), (0.5, 0.2, 1.0), (1.0, 0.0, 0.0, 0.0),
                      description_id(d), d)
    later = dataclasses.replace(first, first_beam=2, codes=bytes(range(6)), description=None)
    return tuple(_wire(c)["p"] for c in (first, later))


__all__ = ["UNPACK_LIMITS", "FloatSlot", "PayloadModel", "WireModel", "encoder_verdict",
           "wire_model"]
