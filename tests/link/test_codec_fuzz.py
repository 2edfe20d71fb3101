"""Fuzzing decode: whatever arrives, it returns a valid Message or raises Rejected.

Three generators, bounded in examples and time: random bytes, mutations of valid
datagrams (bit flips, byte changes, truncation, extension, splices) with and without a
key, and random well-formed msgpack values (the structure-aware case the byte fuzzers
rarely reach).
"""

from __future__ import annotations

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.link.codec import REASONS, Rejected, decode, encode
from common.link.protocol import Command, Header, Message
from tests.link.factories import KEY, message, reference, state

FUZZ = settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))


def _check(data: bytes, key: bytes | None) -> None:
    try:
        msg = decode(data, key)
    except Rejected as exc:
        assert exc.reason in REASONS
        return
    # Accepted: it must be valid by the sender's rules too, and survive a round trip.
    assert isinstance(msg, Message)
    assert decode(encode(msg, key), key) == msg


@FUZZ
@given(st.binary(max_size=1100), st.sampled_from([None, KEY]))
def test_random_bytes(data: bytes, key: bytes | None) -> None:
    _check(data, key)


# Seeds for mutation: fixed valid datagrams, cheap to draw (generating a fresh message per
# example would spend most of the time budget in hypothesis, not in decode).
_SEEDS = [
    (encode(m, k), k)
    for m in (message(reference()), message(state()), message(state(ref_age_ms=None)),
              message(reference(pilot="", command=Command.NONE)),
              # extreme integers and strings: other msgpack encodings to corrupt
              Message(Header("x" * 16, 2**64 - 1, 2**64 - 1, 2**63, 1, 2**32, 7),
                      state(overruns=2**64 - 1, refs_accepted=2**32, failsafe="link_lost")),
              Message(Header("m", 1, 0, 0), reference(pilot="Ünïcødé pilot", xi_v=(-1e3, 0.0,
                      1e-300), command_counter=2**32 - 1)))
    for k in (None, KEY)
]


@st.composite
def mutated(draw: st.DrawFn) -> tuple[bytes, bytes | None]:
    seed, key = draw(st.sampled_from(_SEEDS))
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "truncate", "extend", "insert", "delete"]))
        if not data:
            op = "extend"
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.integers(0, 255))
        elif op == "truncate":
            del data[i:]
        elif op == "extend":
            data += draw(st.binary(min_size=1, max_size=64))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del data[i:i + draw(st.integers(1, 8))]
    return bytes(data), key


@FUZZ
@given(mutated())
def test_mutated_valid_datagrams(case: tuple[bytes, bytes | None]) -> None:
    data, key = case
    _check(data, key)


_leaf = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
         | st.text(max_size=40) | st.binary(max_size=8))
_values = st.recursive(
    _leaf,
    lambda kids: st.lists(kids, max_size=6)
    | st.dictionaries(st.sampled_from(["v", "t", "id", "ss", "n", "ts", "ec", "eh", "es", "p",
                                       "x", "xd", "q", "qy", "c", "cn", "pl", "md", "zz"]),
                      kids, max_size=12),
    max_leaves=40,
)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(_values, st.sampled_from(["ref", "state", "nope"]))
def test_random_msgpack_structures(value: object, mtype: str) -> None:
    if isinstance(value, dict):
        value.setdefault("v", 1)
        value.setdefault("t", mtype)
    _check(msgpack.packb(value, use_bin_type=True), None)
