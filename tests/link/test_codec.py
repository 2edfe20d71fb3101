"""encode/decode: round trips, and every reject reason from a crafted datagram.

Crafted datagrams get a valid trailer (:func:`common.link.codec.seal`: the CRC-32, or the
tag with a key) wherever the test is about what lies behind the integrity check.
"""

from __future__ import annotations

import math
import timeit
import zlib
from collections.abc import Iterator

import msgpack
import pytest
from hypothesis import given, settings

from common.link.codec import (
    CRC_BYTES,
    REASONS,
    TAG_BYTES,
    Rejected,
    check_key,
    crc_trailer,
    decode,
    encode,
    mac_tag,
    seal,
)
from common.link.protocol import (
    MAX_DATAGRAM_BYTES,
    VERSION,
    Message,
    MessageType,
    Reference,
    StateReport,
)
from tests.support.link_factories import KEY, header, message, messages, reference, state


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_without_key(msg: Message) -> None:
    data = encode(msg)
    assert decode(data) == msg
    assert data[-CRC_BYTES:] == zlib.crc32(data[:-CRC_BYTES]).to_bytes(4, "big")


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
        assert len(tagged) == len(plain) - CRC_BYTES + TAG_BYTES
        assert tagged[:-TAG_BYTES] == plain[:-CRC_BYTES]  # same body, other trailer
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
    return msgpack.unpackb(encode(msg or message())[:-CRC_BYTES], raw=False)


def _pack(obj: object, key: bytes | None = None) -> bytes:
    """``obj`` packed, with a valid trailer: it reaches the checks behind the trailer's."""
    return seal(msgpack.packb(obj, use_bin_type=True), key)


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


_GARBAGE = [b"", b"\xc1", b"\x92\x01", b"hello world", b"\xff" * 40,
            msgpack.packb({1: 2}), msgpack.packb({"a": b"bin"}),
            msgpack.packb({"p": "é"})[:-1], b"\x91" * 600]


@pytest.mark.parametrize("data", _GARBAGE)
def test_garbage_with_a_valid_crc_is_not_msgpack(data: bytes) -> None:
    assert _reason(seal(data)) in ("not_msgpack", "schema")


@pytest.mark.parametrize("data", [*_GARBAGE, b"\x00", b"\x00\x00\x00", msgpack.packb([1, 2]),
                                  msgpack.packb({"v": 1})])
def test_garbage_without_a_valid_crc_is_bad_checksum(data: bytes) -> None:
    assert _reason(data) == "bad_checksum"
    wrong_crc = bytes(a ^ 0x5A for a in crc_trailer(data))
    assert _reason(data + wrong_crc) == "bad_checksum"
    assert _reason(data, KEY) == "bad_mac"


def test_garbage_variants_exact() -> None:
    assert _reason(seal(b"")) == "not_msgpack"  # 4 bytes: the CRC of an empty body
    assert _reason(seal(b"\xc1")) == "not_msgpack"  # never-used type byte
    assert _reason(_pack({1: 2})) == "not_msgpack"  # non-string map key
    assert _reason(_pack([1, 2, 3])) == "schema"  # well-formed, not a map
    assert _reason(_pack(_wire()) + b"x") == "bad_checksum"  # a byte after the CRC
    body = msgpack.packb(_wire())
    assert _reason(seal(body + b"x")) == "not_msgpack"  # a byte after the map, under the CRC
    assert _reason(_pack("a" * 200)) == "not_msgpack"  # string over the limit
    assert _reason(_pack(list(range(40)))) == "not_msgpack"  # array over the limit (32)


def test_bad_checksum_examples() -> None:
    good = encode(message())
    body, crc = good[:-CRC_BYTES], good[-CRC_BYTES:]
    assert crc == crc_trailer(body)
    assert _reason(b"") == "bad_checksum"  # shorter than the trailer
    assert _reason(body) == "bad_checksum"  # no trailer at all (a pre-CRC sender)
    assert _reason(body + bytes(a ^ 0xFF for a in crc)) == "bad_checksum"
    assert _reason(good[:-1]) == "bad_checksum"  # truncated
    assert _reason(good + b"\x00") == "bad_checksum"  # extended
    assert _reason(good[1:]) == "bad_checksum"
    # two corruptions, the second restoring neither the body nor the CRC
    w = _wire()
    w["p"]["x"] = [0.5, 1.0, 25.0]  # a steering change...
    assert _reason(msgpack.packb(w) + crc) == "bad_checksum"  # ...under the genuine CRC
    with pytest.raises(Rejected) as info:
        decode(body)
    assert "without the CRC-32 trailer" in info.value.detail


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
    msg = decode(_pack(w))
    assert isinstance(msg.payload, Reference)
    assert msg.payload.q_v == pytest.approx((1.0005, 0.0, 0.0, 0.0))  # accepted as sent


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
    w["v"] = VERSION + 1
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


def _bit_flips(data: bytes) -> Iterator[tuple[int, bytes]]:
    """(bit index, ``data`` with that bit flipped), for every bit."""
    for i in range(len(data) * 8):
        b = bytearray(data)
        b[i // 8] ^= 1 << (i % 8)
        yield i, bytes(b)


@pytest.mark.parametrize("payload", [reference(), state()], ids=["reference", "state"])
def test_every_single_bit_flip_is_rejected(payload: object) -> None:
    """Exhaustive over every bit of one datagram, body and trailer: without a key the
    flip is always "bad_checksum" (CRC-32 detects every burst of <= 32 bits), with a key
    always "bad_mac"; never accepted, never another reason."""
    m = message(payload)  # type: ignore[arg-type]
    for key, want in ((None, "bad_checksum"), (KEY, "bad_mac")):
        data = encode(m, key)
        assert decode(data, key) == m
        reasons = {(i, _reason(flipped, key)) for i, flipped in _bit_flips(data)}
        assert len(reasons) == 8 * len(data)
        assert {r for _, r in reasons} == {want}, sorted(r for r in reasons if r[1] != want)


def test_cross_configuration_diagnostics() -> None:
    """A key on one side only reads as such, not as corruption; corruption stays that."""
    for p in (reference(), state()):
        m = message(p)
        plain, tagged = encode(m), encode(m, KEY)
        # keyed sender -> keyless receiver: the tag is recognised
        assert _reason(tagged) == "unexpected_mac"
        assert _reason(tagged[:-1] + bytes([tagged[-1] ^ 1])) == "unexpected_mac"  # any tag
        # keyless sender -> keyed receiver: the CRC trailer is recognised
        assert _reason(plain, KEY) == "missing_mac"
        # ...but a keyless datagram corrupted on the way is just a bad tag there
        flipped = bytearray(plain)
        flipped[20] ^= 0x04
        assert _reason(bytes(flipped), KEY) == "bad_mac"
        assert _reason(plain[:-CRC_BYTES], KEY) == "bad_mac"  # bare body: no CRC, no tag
        # keyless on both sides, corrupted: bad_checksum
        assert _reason(bytes(flipped)) == "bad_checksum"
        with pytest.raises(Rejected) as info:
            decode(bytes(flipped))
        assert "CRC-32 mismatch" in info.value.detail
        # a keyed datagram corrupted in its body no longer looks keyed: bad_checksum
        flipped = bytearray(tagged)
        flipped[5] ^= 0x80
        assert _reason(bytes(flipped)) == "bad_checksum"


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
    assert _reason(seal(body), KEY) == "missing_mac"  # the same forgery, as keyless sends it
    assert _reason(seal(body, KEY)) == "unexpected_mac"
    assert decode(seal(body, KEY), KEY).payload.command.value == "disarm"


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
    """Worst case (longest strings, widest integers, key on: a 16-byte tag, longer than
    the 4-byte CRC) stays under 512 bytes, the lowest ``[link] max_datagram_bytes`` the
    config accepts."""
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
        assert len(encode(Message(h, p))) == len(data) - TAG_BYTES + CRC_BYTES


def test_version_2_peer_is_rejected_with_the_reason() -> None:
    """A peer from before the command results (wire v2) is refused, saying why."""
    w = _wire(message(state()))
    w["v"] = 2
    for k in ("cr", "cw"):
        w["p"].pop(k)
    with pytest.raises(Rejected) as info:
        decode(_pack(w))
    assert info.value.reason == "bad_version"
    assert "got 2, this code speaks 7" in str(info.value)
    assert "command results of v3" in str(info.value) and "update it" in str(info.value)


def _refusal(version: int, drop: tuple[str, ...] = ()) -> str:
    """What a state of ``version`` (less the keys ``drop``) is refused with: bad_version."""
    w = _wire(message(state()))
    w["v"] = version
    for k in drop:
        w["p"].pop(k)
    with pytest.raises(Rejected) as info:
        decode(_pack(w))
    assert info.value.reason == "bad_version"
    return str(info.value)


def test_version_3_peer_is_rejected_as_one_from_before_the_scans() -> None:
    """A v3 peer (no scans) is refused as bad_version with the v4 hint, and a newer one
    is told apart."""
    assert _refusal(3).endswith("got 3, this code speaks 7 (a peer from before the "
                                "scans of v4: update it)")
    assert "(a newer peer: update this side)" in _refusal(8)


def test_the_playout_is_held_as_the_wire_carries_it() -> None:
    """H in whole ms, the fractions to 1e-4 (a few bytes a report): a report round-trips
    exactly, and what the slave computed is rounded once, when the report is made."""
    from common.link.protocol import StateReport as S

    s = state(playout="timeline", playout_ms=372.4, late_fraction=0.026349,
              extrapolated_fraction=1 / 3)
    assert (s.playout_ms, s.late_fraction, s.extrapolated_fraction) == (372.0, 0.0263, 0.3333)
    back = decode(encode(message(s))).payload
    assert isinstance(back, S) and back == s


def test_version_6_peer_is_rejected_as_one_from_before_the_float32_rangers() -> None:
    """A v6 state (the same map as v7: only a description's rangers changed) is refused
    as bad_version, with the v7 hint."""
    assert _refusal(6).endswith("got 6, this code speaks 7 (a peer from before the "
                                "float32 rangers of v7: update it)")


def test_version_5_peer_is_rejected_as_one_from_before_the_32_rangers() -> None:
    """A v5 state (the same map as v6) is refused as bad_version, with the v6 hint; a v4
    one (no po, ph, lf, xf) with the v5 hint."""
    assert _refusal(5).endswith("got 5, this code speaks 7 (a peer from before the "
                                "32 rangers of v6: update it)")
    assert _refusal(4, ("po", "ph", "lf", "xf")).endswith(
        "got 4, this code speaks 7 (a peer from before the playout fields of v5: update it)")


@pytest.mark.parametrize(("po", "ph", "lf", "xf", "reason"), [
    ("timeline", 120, 100, 20, None),          # H 120 ms, 1 % late, 0.2 % extrapolated
    ("buffer", 480, 120, 0, None),
    ("off", None, 0, 0, None),
    ("off", 120, 0, 0, "schema"),              # an H shown while none is applied
    ("timeline", None, 0, 0, "schema"),        # a playout without its H
    ("jitter", 50, 0, 0, "schema"),            # not a playout
    ("buffer", -1, 0, 0, "schema"),            # not an unsigned integer
    ("buffer", 120.0, 0, 0, "schema"),         # H in whole ms, not a float
    ("timeline", 100, 15_000, 0, "out_of_bounds"),  # a fraction above 1
    ("timeline", 100, 0, 10_001, "out_of_bounds"),
    ("buffer", 3_600_001, 0, 0, "out_of_bounds"),
])
def test_the_playout_fields_are_checked(po: str, ph: int | None, lf: int, xf: int,
                                        reason: str | None) -> None:
    w = _wire(message(state()))
    w["p"].update(po=po, ph=ph, lf=lf, xf=xf)
    if reason is None:
        s = decode(_pack(w)).payload
        assert isinstance(s, StateReport)
        assert (s.playout, s.playout_ms, s.late_fraction, s.extrapolated_fraction) == (
            po, None if ph is None else float(ph), lf / 10_000, xf / 10_000)
        return
    with pytest.raises(Rejected) as info:
        decode(_pack(w))
    assert info.value.reason == reason


@pytest.mark.parametrize(("cr", "cw"), [
    ("done", "flying"),          # a reason where none belongs
    ("refused", ""),             # a refusal without its reason
    ("refused", "link_lost_hold"),  # an abort's reason on a refusal
    ("aborted", "flying"),       # a refusal's reason on an abort
    ("refused", "because"),      # not a documented reason
    ("maybe", ""),               # not a result
    ("none", "already_armed"),
])
def test_command_results_and_reasons_are_checked(cr: str, cw: str) -> None:
    w = _wire(message(state()))
    w["p"]["cr"], w["p"]["cw"] = cr, cw
    assert _reason(_pack(w)) == "schema"


def test_command_results_round_trip() -> None:
    for cr, cw in (("refused", "flying"), ("aborted", "fc_refused"), ("accepted", "")):
        m = message(state(command_result=cr, command_reason=cw))
        back = decode(encode(m, KEY), KEY).payload
        assert (back.command_result, back.command_reason) == (cr, cw)  # type: ignore[union-attr]
    w = _wire(message(state()))
    w["p"]["cr"] = 1  # a type confusion
    assert _reason(_pack(w)) == "schema"


def test_version_1_peer_is_rejected_with_the_reason() -> None:
    """A peer from before the [control] fields (wire v1) is refused, saying why."""
    w = _wire()
    w["v"] = 1
    for k in ("cm", "f"):
        w["p"].pop(k, None)
    with pytest.raises(Rejected) as info:
        decode(_pack(w))
    assert info.value.reason == "bad_version"
    assert "v2" in str(info.value) and "update it" in str(info.value)


def test_ground_force_round_trips_and_is_checked() -> None:
    """Reference.F_u and control travel; a NaN force or an unknown control is refused."""
    r = reference()
    g = Reference(r.xi_v, r.xi_dot_v, r.q_v, r.q_vpsi, control="ground",
                  F_u=(0.1, -0.2, 4.1))
    out = decode(encode(message(g))).payload
    assert out.control == "ground" and out.F_u == (0.1, -0.2, 4.1)
    for bad, reason in ((Reference(r.xi_v, r.xi_dot_v, r.q_v, r.q_vpsi, control="ground",
                                   F_u=(float("nan"), 0.0, 4.0)), "non_finite"),
                        (Reference(r.xi_v, r.xi_dot_v, r.q_v, r.q_vpsi, control="remote"),
                         "schema")):
        with pytest.raises(Rejected) as info:
            encode(message(bad))
        assert info.value.reason == reason
