"""The structure-aware fuzzer's mutators (lab.netlab.fuzz_cases): each case is refused by
the codec for a reason it was designed for, and nothing it makes would be used.

These are the fast checks behind the live campaigns (test_fuzz_live.py, ``make fuzz``):
the wire model follows ``common.link`` (version, keys, bounds), every family meets the
decoder with the reasons PROTOCOL.md §8 gives for it, and the guard refuses to send a
valid message.
"""

from __future__ import annotations

import math
from collections import Counter

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.link import codec, protocol
from common.link.codec import REASONS, seal
from common.link.protocol import MessageType
from lab.netlab.fuzz import Fuzzer, ReceiverModel, WouldBeUsedError, predict
from lab.netlab.fuzz_cases import NET_REASON, Case, CaseMaker
from lab.netlab.fuzz_wire import wire_model

KEY = b"fuzz-test-key-0123456789abcdef"
PEER_SESSION = 0x0123456789ABCDEF
OWN_SESSION = 0x1111222233334444
WIRE = wire_model()
RECEIVERS = {"slave": (MessageType.REFERENCE, "master"), "master": (MessageType.STATE, "slave")}


def _fuzzer(target: str, key: bytes | None, seed: int = 1, **kw: object) -> Fuzzer:
    receives, peer = RECEIVERS[target]
    return Fuzzer(receives=receives, peer_id=peer, key=key, seed=seed,
                  peer_session=PEER_SESSION, stale_floor=1000, own_session=OWN_SESSION,
                  model=WIRE, **kw)  # type: ignore[arg-type]


def test_the_wire_model_is_read_from_common_link() -> None:
    assert WIRE.version == protocol.VERSION
    assert set(WIRE.envelope_keys) == set(codec._HEADER_KEYS)
    for mtype, keys in ((MessageType.REFERENCE, codec.REFERENCE_KEYS),
                        (MessageType.STATE, codec.STATE_KEYS)):
        pm = WIRE.payloads[mtype]
        assert set(pm.base_wire) == set(keys) == set(pm.present_wire)
        assert all(pm.present_wire[k] is not None for k in pm.nilable)
    # the bounds found by bisection against the encoder are protocol.py's
    bounds = {(s.key, mt.value): s.upper for mt, pm in WIRE.payloads.items() for s in pm.floats}
    assert bounds[("x", "ref")] == pytest.approx(protocol.MAX_POSITION_M, rel=1e-9)
    assert bounds[("xd", "state")] == pytest.approx(protocol.MAX_VELOCITY_M_S, rel=1e-9)
    assert bounds[("rw", "state")] == pytest.approx(protocol.MAX_ROTOR_SPEED_RAD_S, rel=1e-9)


def test_every_float_on_the_wire_is_bounded_and_must_be_finite() -> None:
    """PROTOCOL.md §3: each float has a range and none may be NaN or infinite."""
    assert WIRE.unbounded() == []
    for pm in WIRE.payloads.values():
        for slot in pm.floats:
            assert slot.verdicts[math.inf] == "non_finite", slot
            assert math.isnan(next(k for k in slot.verdicts if k != k))
            assert slot.verdicts[1e308] in ("out_of_bounds", "not_unit_quaternion"), slot


@pytest.mark.parametrize("target", sorted(RECEIVERS))
@pytest.mark.parametrize("key", [None, KEY], ids=["crc", "key"])
def test_every_family_is_refused_for_the_reasons_it_was_designed_for(target: str,
                                                                     key: bytes | None) -> None:
    fz = _fuzzer(target, key)
    got: dict[str, Counter[str]] = {f: Counter() for f in fz.maker.families}
    for _ in range(3000):
        p = fz.next()
        got[p.case.family][p.reason] += 1
    assert fz.surprises == {}, fz.surprise_examples
    assert all(got.values()), {f: c for f, c in got.items() if not c}
    reasons = Counter()
    for c in got.values():
        reasons.update(c)
    # the reasons the fuzzer reaches: all of §8 but the ones it cannot make (module doc)
    unreachable = {"old_session", "unconfirmed", "duplicate", "internal", "unknown_sensor"}
    unreachable |= {"bad_checksum", "unexpected_mac"} if key else {"bad_mac", "missing_mac"}
    assert set(reasons) == set(REASONS) - unreachable, sorted(reasons)


@pytest.mark.parametrize("target", sorted(RECEIVERS))
def test_each_net_alone_is_refused_for_its_own_reason(target: str) -> None:
    fz = _fuzzer(target, KEY)
    for net in fz.maker.nets:
        m, _ = fz.maker.envelope(net)
        case = Case("net", seal(msgpack.packb(m), KEY), frozenset({NET_REASON[net]}))
        assert fz.prepare(case).reason == NET_REASON[net]


def test_a_case_the_receiver_would_use_is_never_sent() -> None:
    """The guard: a valid message of the genuine session, ahead of its sequence."""
    fz = _fuzzer("slave", KEY)
    m, _ = fz.maker.envelope("stale")
    m["n"] = 10**9  # ahead of the genuine master: the slave would take it
    with pytest.raises(WouldBeUsedError):
        fz.prepare(Case("net", seal(msgpack.packb(m), KEY), frozenset({"stale"})))
    m["n"], m["ss"], m["es"] = 5, 0xBEEF, OWN_SESSION  # a new session echoing ours
    with pytest.raises(WouldBeUsedError):
        fz.prepare(Case("net", seal(msgpack.packb(m), KEY), frozenset({"stale"})))


def test_a_decoder_that_lets_a_defect_through_is_a_surprise_not_a_use(monkeypatch) -> None:
    """If the codec stopped checking NaN, the nets would still refuse the datagram, and
    the fuzzer would count it as a surprise (the campaign fails on any)."""
    monkeypatch.setattr(protocol, "_finite", lambda values: True)
    fz = _fuzzer("slave", None, families=("float_hostile",))
    for _ in range(300):
        fz.next()
    assert any(k.startswith("float_hostile:") for k in fz.surprises), fz.surprises


def test_truncation_and_bitflips_walk_every_byte_and_bit() -> None:
    fz = _fuzzer("master", None, families=("truncate_datagram", "bitflip"))
    cuts = {len(fz.maker._truncate_datagram().datagram) for _ in range(400)}
    assert {0, 1, 2, 3} <= cuts
    flips = [fz.maker._bitflip() for _ in range(64)]
    assert all(c.expected == {"bad_checksum"} for c in flips)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), target=st.sampled_from(sorted(RECEIVERS)),
       keyed=st.booleans())
def test_any_seed_makes_only_refused_datagrams(seed: int, target: str, keyed: bool) -> None:
    key = KEY if keyed else None
    receives, peer = RECEIVERS[target]
    maker = CaseMaker(WIRE, receives=receives, peer_id=peer, key=key, seed=seed,
                      peer_session=PEER_SESSION, stale_floor=50, avoid_echo=OWN_SESSION)
    rx = ReceiverModel(receives, peer, key, PEER_SESSION, 50, OWN_SESSION)
    for _ in range(30):
        case = maker.next()
        reason = predict(case.datagram, rx, WIRE.max_datagram_bytes)
        assert reason is not None and reason in case.expected, (case.family, reason,
                                                                case.datagram.hex())


def _passing_row(keyed: bool = False) -> dict:
    pred = {"schema": 700, "bad_version": 50, "stale": 150, "unknown_sender": 100}
    return {"target": "slave", "keyed": keyed, "count": 1000, "sent": 1000, "send_errors": 0,
            "surprises": {}, "kernel_drops": 0, "predicted_by_reason": pred,
            "observed_by_reason": dict(pred), "observed_total": 1000, "slave_sessions": 1,
            "slave_lost": 0, "refs_accepted": 3000, "refs_sent": 3050,
            "slave_datagrams_received": 4000,
            "failsafes": {}, "master_failsafes": 0, "slave_final_mode": "flying",
            "master_saw_mode": "flying", "rss_kb_before": 160_000, "rss_kb_after": 161_000,
            "hover_error_m": 0.0121, "twin_hover_error_m": 0.0120}


@pytest.mark.parametrize("broken, says", [
    ({"observed_by_reason": {"schema": 700, "bad_version": 50, "stale": 149,
                             "unknown_sender": 100}, "observed_total": 999}, "stale counted 149"),
    ({"observed_by_reason": {"schema": 750, "stale": 150, "unknown_sender": 100}},
     "bad_version counted 0"),
    ({"observed_total": 1001}, "reasons sum to 1000"),
    ({"slave_lost": 3}, "something else was accepted"),
    ({"slave_sessions": 2}, "something else was accepted"),
    ({"refs_accepted": 3051}, "accepted 3051 references"),
    ({"surprises": {"float_hostile:unknown_sender": 3}}, "surprises"),
    ({"kernel_drops": 101}, "kernel drops"),
    ({"failsafes": {"link_lost_hold": 1}}, "failsafes"),
    ({"slave_final_mode": "hold"}, "not flying"),
    ({"rss_kb_after": 160_000 + 20 * 1024}, "RSS grew"),
    ({"hover_error_m": 0.0145}, "hover error"),
    ({"sent": 999}, "sent 999 of 1000"),
    ({"slave_datagrams_received": 4001}, "not accounted for"),
])
def test_each_campaign_check_fails_when_its_invariant_breaks(broken: dict, says: str) -> None:
    from tests.support.fuzz_campaign import check_row

    assert check_row(_passing_row()) == []
    bad = check_row({**_passing_row(), **broken})
    assert any(says in b for b in bad), bad


def test_a_keyed_slave_may_count_the_genuine_masters_first_references_unconfirmed() -> None:
    from tests.support.fuzz_campaign import check_row

    row = _passing_row(keyed=True)
    row["observed_by_reason"]["unconfirmed"] = 12
    row["observed_total"] += 12
    row["slave_datagrams_received"] += 12
    row["slave_sessions"] = 0  # its first-contact message was one of them
    assert check_row(row) == []
    assert any("unconfirmed" in b for b in check_row({**row, "keyed": False}))
