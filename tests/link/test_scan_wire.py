"""Scans on the wire (v4, PROTOCOL.md §3 "Scan payload", §5 rule 6, §8): quantisation
within its documented bound, chunks that round-trip into the same beams at their poses,
malformed chunks refused for the reason of the table, each counted once, in their own
sequence stream, over UDP and Zenoh."""

from __future__ import annotations

import dataclasses
import math
import struct
import time

import msgpack
import numpy as np
import pytest

from common.link.codec import CRC_BYTES, Rejected, decode, encode, seal
from common.link.endpoint import LinkEndpoint
from common.link.protocol import (
    MAX_SCAN_RANGE_M,
    RANGE_STEP_M,
    Header,
    Message,
    MessageType,
    ScanChunk,
    SensorDescription,
)
from common.link.scan_assembly import ScanAssembler
from common.link.scans import dequantise_ranges, description_of, quantise_ranges, spec_of
from common.world.sensor import PRESETS, SensorSpec
from tests.support.fake_wire import fake_pair
from tests.support.link_factories import KEY, state
from tests.support.scan_factories import chunks_of, lidar_chunks, moving_scan

EXPECT = frozenset({MessageType.STATE, MessageType.SCAN})


def _h(seq: int = 1, session: int = 5) -> Header:
    return Header("slave", session, seq, 7, 0, 0, 0)


def _datagram(c: ScanChunk, key: bytes | None = None, seq: int = 1, session: int = 5) -> bytes:
    return encode(Message(_h(seq, session), c), key)


# -- quantisation ----------------------------------------------------------------------
def test_ranges_are_quantised_to_half_a_millimetre_with_invalid_and_no_return_apart() -> None:
    rng = np.random.default_rng(1)
    r = np.concatenate([rng.uniform(RANGE_STEP_M, MAX_SCAN_RANGE_M, 100_000),
                        [RANGE_STEP_M, MAX_SCAN_RANGE_M, 0.0015, 12.3455]])
    back = dequantise_ranges(quantise_ranges(r))
    assert np.max(np.abs(back - r)) <= RANGE_STEP_M / 2 + 1e-12
    special = np.array([np.nan, np.inf, 1e-5, 0.0])
    codes = np.frombuffer(quantise_ranges(special), ">u2").tolist()
    assert codes == [0, 65535, 1, 1]  # invalid, no return, the shortest range twice
    back = dequantise_ranges(quantise_ranges(special))
    assert math.isnan(back[0]) and back[1] == math.inf and back[2] == back[3] == RANGE_STEP_M


# -- the description -------------------------------------------------------------------
def test_the_description_carries_every_sensor_spec_field_and_rebuilds_the_beams() -> None:
    assert ([f.name for f in dataclasses.fields(SensorDescription)]
            == [f.name for f in dataclasses.fields(SensorSpec)])
    for spec in PRESETS.values():
        d = description_of(spec)
        assert spec_of(d) == spec
        assert d.beam_count == len(spec.beams()[0])


# -- round trip ------------------------------------------------------------------------
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_a_moving_scan_round_trips_into_its_beams_at_their_poses(preset: str) -> None:
    """Through encode, decode and the assembler: the same beams, the ranges within
    0.5 mm, and each beam's pose interpolated from its chunk's two to within a tick of
    the path (2 ms: time ≤ 2 ms, origin ≤ 5 mm at 1.6 m/s, direction ≤ 3 mrad at 1 rad/s)."""
    spec = PRESETS[preset]
    scan = moving_scan(spec)
    chunks = chunks_of(scan, spec)
    asm = ScanAssembler()
    for i, c in enumerate(chunks):
        msg = decode(encode(Message(_h(i + 1), c), KEY), KEY, expect=EXPECT)
        assert msg.payload == c
        asm.add(msg.payload, 0, lambda ns: ns / 1e9)  # type: ignore[arg-type]
    (out,) = asm.drain(0)
    assert asm.counts.complete == 1 and out.index == scan.index
    np.testing.assert_array_equal(out.beams_body, scan.beams_body)
    fin = np.isfinite(scan.ranges_m)
    assert np.array_equal(np.isnan(out.ranges_m), np.isnan(scan.ranges_m))
    assert np.array_equal(np.isinf(out.ranges_m), np.isinf(scan.ranges_m))
    assert np.max(np.abs(out.ranges_m[fin] - scan.ranges_m[fin])) <= RANGE_STEP_M / 2 + 1e-9
    assert np.max(np.abs(out.t_s - scan.t_s)) <= 0.002 + 1e-9
    assert np.max(np.linalg.norm(out.origins_r - scan.origins_r, axis=1)) <= 0.005
    cos = np.clip(np.sum(out.directions_r * scan.directions_r, axis=1), -1, 1)
    assert np.max(np.arccos(cos)) <= 0.003
    pts_err = np.linalg.norm(out.points_r() - scan.points_r(), axis=1)
    print(f"\n{preset}: {len(chunks)} chunks, point error p50 {np.median(pts_err) * 1e3:.2f} "
          f"mm max {pts_err.max() * 1e3:.2f} mm")


def test_a_lost_chunk_hands_out_the_scan_partial_and_a_later_scan_is_complete() -> None:
    spec = PRESETS["lidar16"]
    first, second = (chunks_of(moving_scan(spec, index=k), spec) for k in (3, 4))
    asm = ScanAssembler()
    for c in first[:4] + first[5:] + second:  # chunk 4 of scan 3 lost
        asm.add(c, 0, lambda ns: ns / 1e9)
    scans = asm.drain(0)
    assert [s.index for s in scans] == [3, 4]
    assert len(scans[0].ranges_m) == 2880 - first[4].beam_count and len(scans[1].ranges_m) == 2880
    assert asm.counts.as_dict() | {"beams": 0} == {
        "chunks": len(first) - 1 + len(second), "scans_complete": 1, "scans_partial": 1,
        "scans_dropped": 0, "beams": 0}


def test_the_scan_queue_is_bounded_and_drops_the_oldest() -> None:
    spec = PRESETS["multiranger"]  # one chunk a scan
    asm = ScanAssembler(max_scans=4)
    for k in range(10):
        (c,) = chunks_of(moving_scan(spec, index=k), spec)
        asm.add(c, 0, lambda ns: ns / 1e9)
    assert [s.index for s in asm.drain(0)] == [6, 7, 8, 9]
    assert asm.counts.dropped == 6 and asm.drain(0) == []


# -- malformed chunks ------------------------------------------------------------------
def _wire(c: ScanChunk) -> dict:
    return msgpack.unpackb(_datagram(c)[:-CRC_BYTES])


def _reason_of(w: dict) -> str:
    with pytest.raises(Rejected) as info:
        decode(seal(msgpack.packb(w, use_bin_type=True)), expect=EXPECT)
    assert info.value.mtype is MessageType.SCAN or info.value.reason == "not_msgpack"
    return info.value.reason


def _desc_case(key: str, value: object) -> dict:
    w = _wire(lidar_chunks()[0])
    w["p"]["r"] = w["p"]["r"][:40]  # 20 beams: room for long descriptions
    w["p"]["d"][key] = value
    return w


def _beyond_its_description() -> dict:
    w = _wire(lidar_chunks()[0])
    w["p"]["b"] = 2880 - len(w["p"]["r"]) // 2 + 1
    return w


def _payload_case(key: str, value: object) -> dict:
    w = _wire(lidar_chunks()[1])
    w["p"][key] = value
    return w


@pytest.mark.parametrize(("case", "reason"), [
    (lambda: _payload_case("r", b"\x00\x01\x02"), "schema"),             # odd length
    (lambda: _payload_case("r", b""), "schema"),                         # no beam
    (lambda: _payload_case("r", [1, 2]), "schema"),                      # not a bin
    (lambda: _payload_case("xa", [math.nan, 0.0, 0.0]), "non_finite"),
    (lambda: _payload_case("qb", [1.0, 0.1, 0.0, 0.0]), "not_unit_quaternion"),
    (lambda: _payload_case("xb", [1001.0, 0.0, 0.0]), "out_of_bounds"),
    (lambda: _payload_case("ta", 2**62), "out_of_bounds"),               # after tb
    (lambda: _payload_case("sd", 2**32), "out_of_bounds"),
    (lambda: _payload_case("b", 40_000), "out_of_bounds"),               # > MAX_SCAN_BEAMS
    (lambda: _payload_case("k", -1), "schema"),
    (lambda: _payload_case("d", []), "schema"),
    (_beyond_its_description, "out_of_bounds"),
    (lambda: _desc_case("az", 0.0), "out_of_bounds"),
    (lambda: _desc_case("az", 0.0001), "out_of_bounds"),
    (lambda: _desc_case("r1", 70.0), "out_of_bounds"),
    (lambda: _desc_case("dp", 1.0), "out_of_bounds"),
    (lambda: _desc_case("ch", [math.inf]), "non_finite"),
    (lambda: _desc_case("ch", [0.0] * 33), "not_msgpack"),               # array > 32
    (lambda: _desc_case("rg", struct.pack("<3f", 2.0, 0.0, 0.0)), "out_of_bounds"),  # not unit
    (lambda: _desc_case("rg", [[1.0, 0.0, 0.0]]), "schema"),      # v6's lists of float64
    (lambda: _desc_case("rg", b"\x00" * 11), "schema"),          # not whole float32 triples
    (lambda: _desc_case("rg", struct.pack("<3f", 0.0, 0.0, 1.0) * 33), "schema"),  # > 32
    (lambda: _desc_case("nm", "bad name"), "schema"),
    (lambda: _desc_case("sc", 1), "schema"),
    (lambda: _desc_case("hz", 1), "schema"),                             # an int, not a float
])
def test_a_malformed_scan_chunk_is_refused_for_its_reason(case, reason: str) -> None:
    assert _reason_of(case()) == reason


def test_more_rangers_than_the_bound_are_refused() -> None:
    """At most MAX_RANGERS (32, the parser's array bound; a datagram holds ~28 of them):
    the check refuses more (a datagram could not carry them anyway)."""
    from common.link.protocol import MAX_RANGERS, check_description
    from common.link.scans import description_of

    d = description_of(PRESETS["scan2d"])
    up = (0.0, 0.0, 1.0)
    assert check_description(dataclasses.replace(d, rangers=(up,) * MAX_RANGERS)) is None
    assert check_description(dataclasses.replace(d, rangers=(up,) * (MAX_RANGERS + 1))) \
        == "schema"


def test_a_bin_anywhere_but_a_scans_ranges_is_schema() -> None:
    w = msgpack.unpackb(encode(Message(Header("slave", 5, 1, 7), state()))[:-CRC_BYTES])
    w["p"]["fs"] = b"ok"
    with pytest.raises(Rejected) as info:
        decode(seal(msgpack.packb(w, use_bin_type=True)), expect=EXPECT)
    assert info.value.reason == "schema"


def test_a_scan_at_the_slave_is_an_unexpected_type() -> None:
    with pytest.raises(Rejected) as info:
        decode(_datagram(lidar_chunks()[0]), expect=MessageType.REFERENCE)
    assert info.value.reason == "unexpected_type" and "scan" in str(info.value)


# -- the endpoint: sessions, own stream, each reject counted once ------------------------
def _slave_heard(master: LinkEndpoint, slave: LinkEndpoint, wm, ws) -> None:
    from tests.support.link_factories import reference

    master.send(reference())
    ws.inbox += wm.sent
    wm.sent.clear()
    slave.poll()
    slave.send(state())
    wm.inbox += ws.sent
    ws.sent.clear()
    assert master.poll()


def test_scans_have_their_own_stream_in_the_state_session_and_each_reject_counts_once() -> None:
    master, wm, slave, ws, _clock = fake_pair(KEY)
    chunks = lidar_chunks()
    # before any state: no session to be in
    slave.send_scan(chunks[0])
    wm.inbox += ws.sent
    ws.sent.clear()
    master.poll()
    assert master.stats.rejected == {"unconfirmed_session": 1}
    _slave_heard(master, slave, wm, ws)
    # the rest of the scan without its first chunk: no description yet
    for c in chunks[1:3]:
        assert slave.send_scan(c) > 0
    wm.inbox += ws.sent
    # then a whole scan, one chunk replayed, and one from a forged session
    ws.sent.clear()
    for c in chunks:
        slave.send_scan(c)
    wm.inbox += [*ws.sent, ws.sent[2]]
    wm.inbox.append(encode(Message(Header("slave", 0xBAD, 1, 7), chunks[0]), KEY))
    ws.sent.clear()
    accepted_before = master.stats.accepted
    master.poll()
    scans = master.drain_scans()
    assert [len(s.ranges_m) for s in scans] == [2880]
    assert master.stats.rejected == {"unconfirmed_session": 2, "unknown_sensor": 2,
                                     "duplicate": 1}
    snap = master.scan_snapshot()
    assert snap["chunks_received"] == 1 + 2 + len(chunks) + 2
    assert snap["chunks_rejected"] == 5 and snap["chunks"] == len(chunks)
    # scans never count as states: no state accepted, none lost, no RTT sample
    assert master.stats.accepted == accepted_before and master.stats.lost == 0
    # the next state follows its own stream: nothing lost although 1 + 2 + 10 scans went
    slave.send(state())
    wm.inbox += ws.sent
    ws.sent.clear()
    assert len(master.poll()) == 1 and master.stats.gaps == 0


def test_a_scan_of_a_replaced_session_is_old_session() -> None:
    master, wm, slave, ws, clock = fake_pair(None)
    _slave_heard(master, slave, wm, ws)
    old = LinkEndpoint(type(ws)(), sender_id="slave", sends=MessageType.STATE, clock=clock,
                       session=slave.session)
    restarted = LinkEndpoint(ws, sender_id="slave", sends=MessageType.STATE, clock=clock)
    restarted._peer_session = master.session  # it heard the master: may switch
    restarted._peer_stamp = 1
    restarted.send(state())
    wm.inbox += ws.sent
    ws.sent.clear()
    master.poll()
    old.send_scan(lidar_chunks()[0])
    wm.inbox += old.transport.sent  # type: ignore[attr-defined]
    master.poll()
    assert master.stats.rejected == {"old_session": 1}


@pytest.mark.parametrize("kind", ["udp", "zenoh"])
def test_scans_cross_real_udp_and_zenoh_transports(kind: str) -> None:
    from tests.link.test_endpoint import _connect, _pair

    master, slave = _pair(kind, KEY, KEY)
    try:
        _connect(master, slave)
        spec = PRESETS["scan2d"]
        for k in range(3):
            for c in chunks_of(moving_scan(spec, index=k), spec):
                assert slave.send_scan(c) > 0
        deadline = time.monotonic() + 3.0
        got: list = []
        while time.monotonic() < deadline and len(got) < 3:
            master.wait(0.05)
            master.poll()
            got += master.drain_scans()
        assert [s.index for s in got] == [0, 1, 2], master.scan_snapshot()
        assert master.stats.rejected == {}
    finally:
        master.close()
        slave.close()


def test_a_chunk_naming_another_description_or_beyond_its_beams_is_not_placed() -> None:
    """The assembler places a chunk by the description its id names, and only there."""
    scan2d, lidar = PRESETS["scan2d"], PRESETS["lidar16"]
    first, later, *rest = chunks_of(moving_scan(scan2d), scan2d)
    asm = ScanAssembler()
    asm.add(first, 0, lambda ns: ns / 1e9)  # stores the scan2d description
    alien = lidar_chunks()[1]               # a lidar16 chunk: its id was never described
    with pytest.raises(Rejected) as info:
        asm.add(alien, 0, lambda ns: ns / 1e9)
    assert info.value.reason == "unknown_sensor"
    beyond = dataclasses.replace(later, first_beam=len(scan2d.beams()[0]) - later.beam_count + 1)
    with pytest.raises(Rejected) as info:
        asm.add(beyond, 0, lambda ns: ns / 1e9)
    assert info.value.reason == "out_of_bounds"
    for c in (later, *rest):
        asm.add(c, 0, lambda ns: ns / 1e9)
    assert [len(s.ranges_m) for s in asm.drain(0)] == [len(scan2d.beams()[0])]
    assert lidar.name == "lidar16"
