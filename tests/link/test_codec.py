"""encode/decode: round trips, and every reject reason from a crafted datagram."""

from __future__ import annotations

import math
import timeit

import msgpack
import pytest
from hypothesis import given, settings

from common.link.codec import REASONS, TAG_BYTES, Rejected, check_key, decode, encode, mac_tag
from common.link.protocol import MAX_DATAGRAM_BYTES, Message, MessageType
from tests.link.factories import KEY, header, message, messages, reference, state


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_without_key(msg: Message) -> None:
    assert decode(encode(msg)) == msg


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_with_key(msg: Message) -> None:
    data = encode(msg, KEY)
    assert decode(data, KEY) == msg
    assert data[-TAG_BYTES:] == mac_tag(KEY, data[:-TAG_BYTES])


def test_round_trip_examples_and_sizes() -> None:
    for p in (reference(), state(), state(ref_age_ms=None), reference(pilot="")):
        m = message(p)
        plain, tagged = encode(m), encode(m, KEY)
        assert decode(plain) == m and decode(tagged, KEY) == m
        assert len(tagged) == len(plain) + TAG_BYTES
        assert len(tagged) < 400  # well under one Ethernet MTU and MAX_DATAGRAM_BYTES


def test_datagram_sizes_and_speed_report(record_property: pytest.RecordProperty) -> None:
    """Not a benchmark, a record: sizes and µs per encode/decode (see the link report)."""
    for name, p in (("reference", reference()), ("state", state())):
        m = message(p)
        for key in (None, KEY):
            data = encode(m, key)
            n = 2000
            enc = timeit.timeit(lambda m=m, key=key: encode(m, key), number=n) / n * 1e6
            dec = timeit.timeit(lambda d=data, key=key: decode(d, key), number=n) / n * 1e6
            tag = "hmac" if key else "plain"
            record_property(f"{name}_{tag}", f"{len(data)} B, encode {enc:.1f} us, "
                                             f"decode {dec:.1f} us")
            assert dec < 2000  # generous: a loaded CI machine must still pass


# -- crafted datagrams: one per reason ---------------------------------------------------
def _wire(msg: Message | None = None) -> dict:
    return msgpack.unpackb(encode(msg or message()), raw=False)


def _pack(obj: object, key: bytes | None = None) -> bytes:
    body = msgpack.packb(obj, use_bin_type=True)
    return body + mac_tag(key, body) if key else body


def _reason(data: bytes, key: bytes | None = None, **kw: object) -> str:
    with pytest.raises(Rejected) as info:
        decode(data, key, **kw)  # type: ignore[arg-type]
    assert info.value.reason in REASONS
    return info.value.reason


def test_too_large() -> None:
    assert _reason(b"\x80" * (MAX_DATAGRAM_BYTES + 1)) == "too_large"
    w = _wire()
    w["p"]["pl"] = "x" * 30
    assert _reason(_pack(w), max_bytes=100) == "too_large"


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x92\x01", b"hello world", b"\xff" * 40,
                                  msgpack.packb({1: 2}), msgpack.packb({"a": b"bin"}),
                                  msgpack.packb({"p": "é"})[:-1], b"\x91" * 600])
def test_garbage_is_not_msgpack(data: bytes) -> None:
    assert _reason(data) in ("not_msgpack", "schema")


def test_garbage_variants_exact() -> None:
    assert _reason(b"") == "not_msgpack"
    assert _reason(b"\xc1") == "not_msgpack"  # never-used type byte
    assert _reason(msgpack.packb({1: 2})) == "not_msgpack"  # non-string map key
    assert _reason(msgpack.packb([1, 2, 3])) == "schema"  # well-formed, not a map
    assert _reason(_pack(_wire()) + b"x") == "not_msgpack"  # trailing byte
    assert _reason(msgpack.packb("a" * 200)) == "not_msgpack"  # string over the limit
    assert _reason(msgpack.packb(list(range(20)))) == "not_msgpack"  # array over the limit


@pytest.mark.parametrize(("path", "value"), [
    (("id",), 7), (("id",), ""), (("id",), "bad id!"), (("ss",), 0), (("n",), -1),
    (("n",), 1.0), (("ts",), "now"), (("ec",), None), (("p", "x"), [1.0, 2.0]),
    (("p", "x"), [1.0, 2.0, 3]), (("p", "x"), [1.0, 2.0, "3"]), (("p", "q"), "q"),
    (("p", "c"), "explode"), (("p", "c"), 1), (("p", "cn"), True), (("p", "pl"), 3),
    (("p", "pl"), "bell\x07"), (("p",), [1, 2]),
])
def test_schema_wrong_types(path: tuple[str, ...], value: object) -> None:
    w = _wire()
    node = w
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    assert _reason(_pack(w)) == "schema"


def test_schema_missing_and_extra_keys() -> None:
    for drop in ("id", "ec", "p"):
        w = _wire()
        del w[drop]
        assert _reason(_pack(w)) == "schema"
    w = _wire()
    w["extra"] = 1
    assert _reason(_pack(w)) == "schema"
    w = _wire()
    del w["p"]["qy"]
    assert _reason(_pack(w)) == "schema"
    w = _wire()
    w["p"]["zz"] = 0.0
    assert _reason(_pack(w)) == "schema"
    w = _wire(message(state()))
    w["p"]["ar"] = 1
    assert _reason(_pack(w)) == "schema"
    w = _wire(message(state()))
    w["p"]["md"] = "crashed"
    assert _reason(_pack(w)) == "schema"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(("kind", "key", "idx"), [
    ("ref", "x", 0), ("ref", "xd", 2), ("ref", "q", 1), ("ref", "qy", 3),
    ("state", "w", 1), ("state", "rw", 0), ("state", "lh", None), ("state", "ra", None),
])
def test_non_finite(bad: float, kind: str, key: str, idx: int | None) -> None:
    w = _wire(message(reference() if kind == "ref" else state()))
    if idx is None:
        w["p"][key] = bad
    else:
        w["p"][key][idx] = bad
    assert _reason(_pack(w)) == "non_finite"


@pytest.mark.parametrize(("key", "q"), [
    ("q", [1.0, 0.0, 0.0, 0.1]), ("qy", [0.0, 0.0, 0.0, 0.0]), ("q", [2.0, 0.0, 0.0, 0.0]),
])
def test_not_unit_quaternion(key: str, q: list[float]) -> None:
    w = _wire()
    w["p"][key] = q
    assert _reason(_pack(w)) == "not_unit_quaternion"
    w = _wire(message(state()))
    w["p"]["q"] = q
    assert _reason(_pack(w)) == "not_unit_quaternion"


def test_unit_quaternion_tolerance_accepts_rounding() -> None:
    w = _wire()
    w["p"]["q"] = [1.0005, 0.0, 0.0, 0.0]
    decode(_pack(w))


@pytest.mark.parametrize(("kind", "key", "value"), [
    ("ref", "x", [1000.5, 0.0, 0.0]), ("ref", "xd", [0.0, -101.0, 0.0]),
    ("state", "x", [0.0, 0.0, -2000.0]), ("state", "w", [0.0, 150.0, 0.0]),
    ("state", "rw", [1e5, 0.0, 0.0, 0.0]), ("state", "lh", -1.0), ("state", "ra", -5.0),
])
def test_out_of_bounds(kind: str, key: str, value: object) -> None:
    w = _wire(message(reference() if kind == "ref" else state()))
    w["p"][key] = value
    assert _reason(_pack(w)) == "out_of_bounds"
    w = _wire(message(reference()))
    w["p"]["cn"] = 2**40
    assert _reason(_pack(w)) == "out_of_bounds"


def test_bad_version_and_type() -> None:
    w = _wire()
    w["v"] = 2
    assert _reason(_pack(w)) == "bad_version"
    assert _reason(_pack({"v": 99, "whatever": 1})) == "bad_version"  # checked before keys
    w = _wire()
    w["t"] = "firmware"
    assert _reason(_pack(w)) == "bad_type"
    w = _wire()
    del w["v"]
    assert _reason(_pack(w)) == "schema"


def test_unexpected_type() -> None:
    data = encode(message(reference()))
    assert decode(data, expect=MessageType.REFERENCE).payload == reference()
    assert _reason(data, expect=MessageType.STATE) == "unexpected_type"


def test_mac_missing_wrong_unexpected() -> None:
    m = message()
    plain, tagged = encode(m), encode(m, KEY)
    assert _reason(plain, KEY) == "missing_mac"
    assert _reason(b"", KEY) == "bad_mac"
    assert _reason(tagged, b"another-key-0123456789") == "bad_mac"
    flipped = bytearray(tagged)
    flipped[10] ^= 0x01  # body corrupted after tagging
    assert _reason(bytes(flipped), KEY) == "bad_mac"
    assert _reason(tagged[:-1], KEY) == "bad_mac"  # truncated tag
    assert _reason(tagged) == "unexpected_mac"  # receiver has no key configured
    # a forged body with a tag made without the key
    w = _wire(m)
    w["p"]["c"] = "disarm"
    body = msgpack.packb(w)
    assert _reason(body + b"\x00" * TAG_BYTES, KEY) == "bad_mac"


def test_encode_refuses_invalid_messages() -> None:
    with pytest.raises(Rejected, match="non_finite"):
        encode(message(reference(xi_v=(math.nan, 0.0, 0.0))))
    with pytest.raises(Rejected, match="not_unit_quaternion"):
        encode(message(state(q_r=(1.0, 1.0, 0.0, 0.0))))
    with pytest.raises(Rejected, match="out_of_bounds"):
        encode(message(state(omega_r=(0.0, 0.0, 1e3))))
    with pytest.raises(Rejected, match="schema"):
        encode(Message(header(session=0), reference()))
    with pytest.raises(ValueError, match="xi_v must be 3 numbers"):
        reference(xi_v=(1.0, 2.0))
    with pytest.raises(ValueError, match="'fly' is not a valid Command"):
        reference(command="fly")


def test_check_key() -> None:
    assert check_key(None) is None
    assert check_key(KEY) == KEY
    with pytest.raises(ValueError, match="at least 16"):
        check_key(b"short")
    with pytest.raises(TypeError, match="must be bytes"):
        check_key("a string key long enough")  # type: ignore[arg-type]


def test_largest_messages_fit_the_smallest_allowed_datagram() -> None:
    """Worst case (longest strings, widest integers, key on) stays under 512 bytes, the
    lowest ``[link] max_datagram_bytes`` the config accepts."""
    from common.link.protocol import Header

    h = Header("x" * 16, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1)
    big = 2**64 - 1
    worst_state = state(failsafe="f" * 24, overruns=big, refs_accepted=big, refs_rejected=big,
                        command_ack=big, xi_r=(-999.123456789, 999.1, 1e-310))
    worst_ref = reference(pilot="\U0001f681" * 32, command_counter=2**32 - 1,
                          command="takeoff")
    for p in (worst_state, worst_ref):
        data = encode(Message(h, p), KEY)
        assert len(data) < 512, (type(p).__name__, len(data))
