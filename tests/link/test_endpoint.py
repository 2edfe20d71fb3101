"""LinkEndpoint over real sockets on 127.0.0.1 (UDP and Zenoh) and over a fake transport.

The real-socket tests are parametrized over both transports: messages flow both ways,
RTT from the echoes is small, sequence statistics are exact, an HMAC key works end to
end, and garbage thrown at the UDP port is counted and does not disturb the link.
"""

from __future__ import annotations

import logging
import socket
import struct
import time
from collections.abc import Iterator
from typing import Any

import pytest

from common.link.codec import Rejected, seal
from common.link.config import LinkConfig, make_transport
from common.link.endpoint import LinkEndpoint, Received
from common.link.protocol import Command, MessageType, Reference, StateReport
from common.link.transport import UdpTransport, require_loopback
from common.link.zenoh_transport import ZenohTransport
from tests.support.fake_wire import NsClock, Wire, fake_pair
from tests.support.link_factories import KEY, reference, state

pytestmark = pytest.mark.timeout(60)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _transports(kind: str) -> tuple[Any, Any]:
    if kind == "udp":
        m = UdpTransport(0, 0)
        s = UdpTransport(0, m.local_port)
        m.set_peer_port(s.local_port)
        return m, s
    port = _free_tcp_port()
    s = ZenohTransport("quadtele/test/state", "quadtele/test/ref", listen_port=port)
    m = ZenohTransport("quadtele/test/ref", "quadtele/test/state", connect_port=port)
    return m, s


def _pair(kind: str, key_m: bytes | None = None,
          key_s: bytes | None = None) -> tuple[LinkEndpoint, LinkEndpoint]:
    tm, ts = _transports(kind)
    master = LinkEndpoint(tm, sender_id="master", sends=MessageType.REFERENCE, key=key_m)
    slave = LinkEndpoint(ts, sender_id="slave", sends=MessageType.STATE, key=key_s)
    return master, slave


@pytest.fixture(params=["udp", "zenoh"])
def kind(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def pair(kind: str) -> Iterator[tuple[LinkEndpoint, LinkEndpoint]]:
    master, slave = _pair(kind)
    yield master, slave
    master.close()
    slave.close()


def _connect(master: LinkEndpoint, slave: LinkEndpoint, timeout_s: float = 5.0) -> None:
    """Exchange until each side has accepted one message (Zenoh needs ~0.1-0.3 s)."""
    deadline = time.monotonic() + timeout_s
    got_m = got_s = False
    while not (got_m and got_s):
        assert time.monotonic() < deadline, "link did not come up"
        master.send(reference())
        slave.send(state())
        time.sleep(0.01)
        got_s |= bool(slave.poll())
        got_m |= bool(master.poll())


def _exchange(master: LinkEndpoint, slave: LinkEndpoint, n: int,
              period_s: float = 0.002) -> tuple[list[Received], list[Received]]:
    """n rounds of: master sends, slave drains and answers, master drains."""
    at_slave: list[Received] = []
    at_master: list[Received] = []
    for i in range(n):
        master.send(reference(xi_v=(0.01 * i, 1.0, 0.0)))
        slave.wait(0.05)
        at_slave += slave.poll()
        slave.send(state(refs_accepted=i))
        master.wait(0.05)
        at_master += master.poll()
        time.sleep(period_s)
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and (len(at_slave) < n or len(at_master) < n):
        time.sleep(0.005)
        at_slave += slave.poll()
        at_master += master.poll()
    return at_slave, at_master


def test_messages_flow_both_ways_with_small_rtt(
        kind: str, pair: tuple[LinkEndpoint, LinkEndpoint],
        record_property: pytest.RecordProperty) -> None:
    master, slave = pair
    _connect(master, slave)
    s0, m0 = slave.stats.accepted, master.stats.accepted
    at_slave, at_master = _exchange(master, slave, 200)
    assert len(at_slave) == 200 and len(at_master) == 200
    assert [rx.payload.xi_v[0] for rx in at_slave] == pytest.approx(
        [0.01 * i for i in range(200)])
    assert all(isinstance(rx.payload, Reference) for rx in at_slave)
    assert all(isinstance(rx.payload, StateReport) for rx in at_master)
    seqs = [rx.header.seq for rx in at_slave]
    assert seqs == list(range(seqs[0], seqs[0] + 200))
    assert all(rx.confirmed for rx in at_master)  # echoes carry the master's session
    for ep, before in ((slave, s0), (master, m0)):
        snap = ep.snapshot()
        assert ep.stats.accepted - before == 200
        assert snap["rejected"] == 0 and snap["lost"] == 0 and snap["duplicates"] == 0
        assert snap["rtt_samples"] >= 150
        assert 0.0 < snap["rtt_ms_p50"] < 20.0, snap
        assert snap["one_way_ms_p50"] >= 0.0
    m = master.snapshot()
    record_property(f"{kind}_rtt_ms", f"p50 {m['rtt_ms_p50']:.3f} p99 {m['rtt_ms_p99']:.3f}; "
                                      f"one-way p50 {m['one_way_ms_p50']:.3f}; "
                                      f"jitter {m['jitter_ms']:.3f}")
    logging.getLogger(__name__).info("%s RTT %s", kind, m)


def test_hmac_end_to_end_and_key_mismatch(kind: str) -> None:
    master, slave = _pair(kind, KEY, KEY)
    with master, slave:
        _connect(master, slave)
        at_slave, at_master = _exchange(master, slave, 20, period_s=0.0)
        assert len(at_slave) == 20 and len(at_master) == 20
        assert master.snapshot()["authenticated"] is True
    master, slave = _pair(kind, KEY, b"a-different-key-of-32-bytes!!!!!")
    with master, slave:
        deadline = time.monotonic() + 3.0
        while slave.stats.rejected["bad_mac"] < 5:
            assert time.monotonic() < deadline
            master.send(reference())
            time.sleep(0.01)
            assert slave.poll() == []
        assert slave.stats.accepted == 0
    master, slave = _pair(kind, None, KEY)  # an unauthenticated sender
    with master, slave:
        deadline = time.monotonic() + 3.0
        while slave.stats.rejected["missing_mac"] < 5:
            assert time.monotonic() < deadline
            master.send(reference())
            time.sleep(0.01)
            assert slave.poll() == []
        assert set(slave.stats.rejected) == {"missing_mac"}, slave.stats.rejected
    master, slave = _pair(kind, KEY, None)  # an authenticated sender, a keyless receiver
    with master, slave:
        deadline = time.monotonic() + 3.0
        while slave.stats.rejected["unexpected_mac"] < 5:
            assert time.monotonic() < deadline
            master.send(reference())
            time.sleep(0.01)
            assert slave.poll() == []
        assert set(slave.stats.rejected) == {"unexpected_mac"}, slave.stats.rejected


def test_udp_garbage_is_counted_and_link_keeps_working(
        caplog: pytest.LogCaptureFixture) -> None:
    master, slave = _pair("udp")
    with master, slave, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        assert isinstance(master.transport, UdpTransport)
        _connect(master, slave)
        # raw (no CRC-32 trailer) or sealed with a valid one, to reach the parser
        garbage = [b"hello", b"\x00" * 2000, seal(b"hello"), seal(b"\x81\xa1v\x63"),
                   seal(b"\xde\xad\xbe\xef" * 50)]
        with caplog.at_level(logging.WARNING, logger="common.link.endpoint"):
            for _ in range(20):
                for g in garbage:
                    raw.sendto(g, ("127.0.0.1", master.transport.local_port))
            time.sleep(0.05)
            assert master.poll() == []
        rej = master.stats.rejected
        assert sum(rej.values()) == 100, rej
        assert master.stats.received == master.stats.accepted + 100
        assert rej["too_large"] == 20 and rej["bad_version"] == 20
        assert rej["not_msgpack"] == 40 and rej["bad_checksum"] == 20
        # Rate-limited logging: one warning per reason, not one per datagram.
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert 1 <= len(warnings) <= 4
        at_slave, at_master = _exchange(master, slave, 10, period_s=0.0)
        assert len(at_slave) == 10 and len(at_master) == 10


@pytest.mark.realtime  # a wall-clock bound: not in make test's idle lane
def test_zenoh_close_is_quick_and_idempotent() -> None:
    master, slave = _pair("zenoh")
    _connect(master, slave)
    t0 = time.monotonic()
    master.close()
    slave.close()
    master.close()
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(RuntimeError, match="after close"):
        master.transport.send(b"x")


def test_endpoints_from_config_both_transports(kind: str) -> None:
    cfg = LinkConfig(transport=kind, master_port=_free_tcp_port(),  # type: ignore[arg-type]
                     slave_port=_free_tcp_port(), zenoh_port=_free_tcp_port(), vehicle="cfgtest")
    with LinkEndpoint.from_config(cfg, "slave") as slave, \
            LinkEndpoint.from_config(cfg, "master") as master:
        _connect(master, slave)
        at_slave, at_master = _exchange(master, slave, 5, period_s=0.0)
        assert at_slave[0].header.sender == "master"
        assert at_master[0].header.sender == "slave"
    with pytest.raises(ValueError, match="role must be"):
        make_transport(cfg, "pilot")  # type: ignore[arg-type]


# -- fake transport: replay, echo/hold arithmetic, bookkeeping ------------------------
def test_replayed_duplicate_stale_and_old_session_datagrams() -> None:
    m, wm, s, ws, _ = fake_pair()
    for i in range(5):
        m.send(reference(command_counter=i))
    d1, d2, d3, d4, d5 = wm.sent
    ws.inbox += [d1, d2, d4, d4, d3, d2, d5, d1]
    got = s.poll()
    assert [rx.header.seq for rx in got] == [1, 2, 4, 5]
    assert s.stats.rejected == {"duplicate": 3, "stale": 1}
    assert s.stats.reordered == 1 and s.stats.lost == 0 and s.stats.duplicates == 3
    # The master restarts (new session, seq from 1). Until it has heard the slave, its
    # datagrams do not echo the slave's session and cannot displace the current one.
    w2 = Wire()
    m2 = LinkEndpoint(w2, sender_id="master", sends=MessageType.REFERENCE, key=KEY)
    m2.send(reference())
    ws.inbox.append(w2.sent[0])
    assert s.poll() == []
    assert s.stats.rejected["unconfirmed_session"] == 1
    # Once it has heard the slave it is accepted; the old life cannot replay.
    s.send(state())
    w2.inbox.append(ws.sent[-1])
    assert len(m2.poll()) == 1
    m2.send(reference())
    ws.inbox += [w2.sent[-1], d5]
    got = s.poll()
    assert [rx.header.session for rx in got] == [m2.session]
    assert s.stats.rejected["old_session"] == 1
    assert s.stats.sessions == 2


def test_replay_from_a_never_seen_session_cannot_cut_off_the_current_master() -> None:
    """A genuine datagram recorded from another master session (valid HMAC) and replayed
    to the slave is dropped, and the real master keeps control."""
    m, wm, s, ws, _ = fake_pair()
    m.send(reference())
    ws.inbox.append(wm.sent[-1])
    assert len(s.poll()) == 1
    other = LinkEndpoint(Wire(), sender_id="master", sends=MessageType.REFERENCE, key=KEY)
    for _ in range(3):
        other.send(reference())
    ws.inbox += other.transport.sent  # type: ignore[attr-defined]
    assert s.poll() == []
    assert s.stats.rejected["unconfirmed_session"] == 3
    m.send(reference())
    ws.inbox.append(wm.sent[-1])
    assert [rx.header.session for rx in s.poll()] == [m.session]


def test_echo_hold_gives_exact_rtt_and_confirmation() -> None:
    m, wm, s, ws, clock = fake_pair()
    m.send(reference())                 # t = 1.000 s
    clock.t += 3_000_000                # 3 ms on the wire
    ws.inbox.append(wm.sent.pop())
    (rx,) = s.poll()
    assert rx.age_ns == 3_000_000 and not rx.confirmed  # slave not heard by master yet
    clock.t += 7_000_000                # the slave holds the stamp 7 ms
    s.send(state())
    clock.t += 2_000_000                # 2 ms back
    wm.inbox.append(ws.sent.pop())
    (back,) = m.poll()
    assert back.confirmed and back.header.echo_hold_ns == 7_000_000
    assert m.stats.rtt_ms(50) == pytest.approx(5.0)  # 3 + 2, not 12
    m.send(reference())
    ws.inbox.append(wm.sent.pop())
    (rx2,) = s.poll()
    assert rx2.confirmed  # now the master echoes the slave's session


def test_wrong_direction_sender_filter_and_send_errors() -> None:
    m, wm, _s, _ws, _ = fake_pair(key=None)
    with pytest.raises(TypeError, match="sends ref messages"):
        m.send(state())
    with pytest.raises(Rejected, match="non_finite"):
        m.send(reference(xi_v=(float("nan"), 0.0, 0.0)))
    assert m.stats.sent == 0 and wm.sent == []
    assert m.send(reference()).header.seq == 1  # refused payloads left no gap
    wm.inbox.append(wm.sent[0])  # a reflected reference back at the master
    assert m.poll() == [] and m.stats.rejected["unexpected_type"] == 1
    only = LinkEndpoint(Wire(), sender_id="slave", sends=MessageType.STATE,
                        accept_from="pilot-a")
    only.transport.inbox.append(wm.sent[0])  # type: ignore[attr-defined]
    assert only.poll() == [] and only.stats.rejected["unknown_sender"] == 1
    with pytest.raises(ValueError, match="sender_id"):
        LinkEndpoint(Wire(), sender_id="has space", sends=MessageType.STATE)


class _DroppingWire(Wire):
    """A transport whose sends fail while ``up`` is False (as a full buffer would)."""

    def __init__(self) -> None:
        super().__init__()
        self.up = False

    def send(self, data: bytes) -> bool:
        if not self.up:
            return False
        return super().send(data)


def test_a_datagram_the_transport_dropped_is_a_send_error_not_sent() -> None:
    w = _DroppingWire()
    m = LinkEndpoint(w, sender_id="master", sends=MessageType.REFERENCE, key=KEY)
    for _ in range(3):
        m.send(reference())
    assert (m.stats.sent, m.stats.bytes_sent, m.stats.send_errors) == (0, 0, 3)
    w.up = True
    msg = m.send(reference())
    assert msg.header.seq == 4  # the dropped ones are a gap at the peer, as on the wire
    snap = m.snapshot()
    assert (snap["sent"], snap["send_errors"]) == (1, 3)
    assert snap["bytes_sent"] == len(w.sent[0]) > 0


class _FullSocket:
    """Stands in for a UDP socket whose send buffer is full (or refuses)."""

    def __init__(self, exc: OSError) -> None:
        self.exc = exc

    def sendto(self, data: bytes, addr: object) -> int:
        raise self.exc

    def close(self) -> None:
        pass


@pytest.mark.parametrize("exc, counter", [
    (BlockingIOError(11, "Resource temporarily unavailable"), "send_failed"),
    (OSError(105, "No buffer space available"), "send_failed"),
    (ConnectionRefusedError(111, "Connection refused"), "refused")])
def test_udp_send_failure_is_reported_and_counted(exc: OSError, counter: str) -> None:
    t = UdpTransport(0, _free_tcp_port())
    real = t._sock
    assert real is not None
    try:
        assert t.send(b"x") is True
        t._sock = _FullSocket(exc)  # type: ignore[assignment]
        m = LinkEndpoint(t, sender_id="master", sends=MessageType.REFERENCE)
        m.send(reference())
        assert t.counters()[counter] == 1
        assert (m.stats.sent, m.stats.bytes_sent, m.stats.send_errors) == (0, 0, 1)
    finally:
        real.close()
    with UdpTransport(0, 0) as t:
        assert t.send(b"x") is False  # no peer port yet


def test_zenoh_put_error_is_reported_and_counted() -> None:
    t = ZenohTransport("qt/test/up", "qt/test/down", listen_port=_free_tcp_port())
    with t:
        assert t.send(b"x") is True

        class _BrokenPublisher:
            def put(self, data: bytes) -> None:
                raise RuntimeError("zenoh: session closed by peer")

        real, t._pub = t._pub, _BrokenPublisher()
        try:
            m = LinkEndpoint(t, sender_id="slave", sends=MessageType.STATE)
            m.send(state())
            assert t.counters()["send_failed"] == 1
            assert (m.stats.sent, m.stats.bytes_sent, m.stats.send_errors) == (0, 0, 1)
        finally:
            t._pub = real


def test_command_is_repeated_and_latest_kept() -> None:
    m, wm, s, ws, _ = fake_pair()
    for _ in range(3):
        m.send(reference(command=Command.TAKEOFF, command_counter=7))
    ws.inbox += wm.sent
    got = s.poll()
    assert {(rx.payload.command, rx.payload.command_counter) for rx in got} == {
        (Command.TAKEOFF, 7)}
    assert s.latest() is got[-1]
    assert s.since_last_valid_s() == 0.0


def test_udp_refuses_non_loopback_and_survives_absent_peer() -> None:
    for host in ("0.0.0.0", "192.168.1.10"):  # beyond loopback: only with a key
        with pytest.raises(ValueError, match=r"beyond loopback: .*hmac_key_env"):
            UdpTransport(0, 47002, host)
        with pytest.raises(ValueError, match=r"beyond loopback|wildcard"):
            UdpTransport(0, 47002, peer_host=host)
    for host in ("localhost", "::1"):  # never: names are not resolved, IPv4 only
        with pytest.raises(ValueError, match="IPv4"):
            UdpTransport(0, 47002, host, remote_ok=True)
    assert require_loopback("127.0.0.1") == "127.0.0.1"
    with UdpTransport(0, _free_tcp_port()) as t:  # nobody listens on the peer port
        for _ in range(5):
            t.send(b"x")
            time.sleep(0.002)
            assert t.poll() == []
        assert t.counters()["send_failed"] == 0
    with UdpTransport(0, 0) as t:
        t.send(b"x")
        assert t.counters()["no_peer"] == 1
    with UdpTransport(0, 1) as a:
        with pytest.raises(OSError, match="cannot bind UDP"):
            UdpTransport(a.local_port, 1)


def test_peer_restart_is_a_new_session_and_link_recovers(kind: str) -> None:
    """The slave process restarts (same ports): the master accepts its new session."""
    tm, ts = _transports(kind)
    master = LinkEndpoint(tm, sender_id="master", sends=MessageType.REFERENCE)
    slave = LinkEndpoint(ts, sender_id="slave", sends=MessageType.STATE)
    with master:
        with slave:
            _connect(master, slave)
            first = slave.session
        if kind == "udp":
            ts2: Any = UdpTransport(ts.local_port, tm.local_port)
        else:  # the listener comes back on the same port; the connector re-dials
            ts2 = ZenohTransport(ts.pub_key, ts.sub_key, listen_port=ts.port)
        with LinkEndpoint(ts2, sender_id="slave", sends=MessageType.STATE) as slave2:
            assert slave2.session != first
            _connect(master, slave2)
            assert master.filter.session_of("slave") == slave2.session
            assert master.stats.sessions == 2
            assert master.stats.rejected["stale"] == 0  # seq restarting at 1 is not stale


def test_a_codec_bug_is_counted_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    import common.link.endpoint as ep

    def broken(*a: object, **k: object) -> None:
        raise KeyError("bug")

    m, wm, s, ws, _ = fake_pair()
    m.send(reference())
    monkeypatch.setattr(ep, "decode", broken)
    ws.inbox += wm.sent * 3
    assert s.poll() == []
    assert s.stats.rejected["internal"] == 3


def _wire_rounds(m: LinkEndpoint, wm: Wire, s: LinkEndpoint, ws: Wire, clock: NsClock, *,
              up_ms: float, down_ms: float, n: int) -> None:
    """n rounds at 100 Hz: master sends, arrives after up_ms; slave answers 1 ms later,
    arrives after down_ms (one clock for both: a shared host)."""
    for _ in range(n):
        m.send(reference())
        clock.t += round(up_ms * 1e6)
        ws.inbox.append(wm.sent.pop())
        s.poll()
        clock.t += 1_000_000
        s.send(state())
        clock.t += round(down_ms * 1e6)
        wm.inbox.append(ws.sent.pop())
        m.poll()
        clock.t += max(0, 10_000_000 - round((up_ms + down_ms + 1) * 1e6))


def test_one_way_delays_both_ways_from_the_echoes() -> None:
    m, wm, s, ws, clock = fake_pair()
    _wire_rounds(m, wm, s, ws, clock, up_ms=3.0, down_ms=3.0, n=300)
    d = m.delay_snapshot(fresh=True)
    assert d["offset_ms"] == pytest.approx(0.0, abs=1e-6)  # one clock
    assert d["in"]["p50_ms"] == pytest.approx(3.0, abs=1e-3)   # slave → master
    assert d["out"]["p50_ms"] == pytest.approx(3.0, abs=1e-3)  # master → slave, by echo
    assert s.delay_snapshot(fresh=True)["in"]["p50_ms"] == pytest.approx(3.0, abs=1e-3)


def test_asymmetric_delay_is_split_evenly_unless_the_clock_is_shared() -> None:
    m, wm, s, ws, clock = fake_pair()
    _wire_rounds(m, wm, s, ws, clock, up_ms=2.0, down_ms=6.0, n=300)
    d = m.delay_snapshot(fresh=True)
    assert d["out"]["p50_ms"] == pytest.approx(4.0, abs=1e-3)  # RTT/2: asymmetry unseen
    assert d["in"]["p50_ms"] == pytest.approx(4.0, abs=1e-3)
    assert d["measured_offset_ms"] == pytest.approx(-2.0, abs=1e-3)
    m2 = LinkEndpoint(wm, sender_id="master", sends=MessageType.REFERENCE, key=KEY,
                      clock=clock, clock_mode="shared")
    s2 = LinkEndpoint(ws, sender_id="slave", sends=MessageType.STATE, key=KEY, clock=clock,
                      clock_mode="shared")
    _wire_rounds(m2, wm, s2, ws, clock, up_ms=2.0, down_ms=6.0, n=100)
    assert m2.delay_snapshot(fresh=True)["in"]["p50_ms"] == pytest.approx(6.0, abs=1e-3)
    assert m2.delay_snapshot(fresh=True)["out"]["p50_ms"] == pytest.approx(2.0, abs=1e-3)


def test_with_the_playout_buffer_a_reordered_reference_is_used_in_order() -> None:
    from common.link.playout import PlayoutConfig

    clock = NsClock()
    wm, ws = Wire(), Wire()
    m = LinkEndpoint(wm, sender_id="master", sends=MessageType.REFERENCE, key=KEY,
                     clock=clock, clock_mode="shared")
    s = LinkEndpoint(ws, sender_id="slave", sends=MessageType.STATE, key=KEY, clock=clock,
                     clock_mode="shared",
                     playout=PlayoutConfig(mode="on", fixed_ms=50.0))
    for _ in range(3):
        m.send(reference())
        clock.t += 10_000_000
    d1, d2, d3 = wm.sent
    ws.inbox += [d1, d3, d2]  # d2 overtaken by d3
    assert s.poll() == []      # all held: sent 30, 20, 10 ms ago, H = 50 ms
    assert s.wait(1.0)         # wakes for the first playout time
    clock.t += 30_000_000      # 60 ms after the first was sent: 1 and 2 are due
    assert [rx.header.seq for rx in s.poll()] == [1, 2]
    clock.t += 10_000_000
    got = s.poll()
    assert [rx.header.seq for rx in got] == [3]
    assert got[0].recv_ns == clock.t and got[0].arrival_ns == clock.t - 40_000_000
    assert s.stats.rejected == {} and s.stats.reordered == 1
    m.send(reference())
    ws.inbox.append(wm.sent[-1])
    clock.t += 60_000_000
    ws.inbox.append(d2)  # replayed: older than what was used, dropped as stale
    assert [rx.header.seq for rx in s.poll()] == [4]
    assert s.stats.rejected == {"duplicate": 1}


def test_a_replayed_old_datagram_moves_neither_the_delays_nor_the_echo() -> None:
    m, wm, s, ws, clock = fake_pair()
    _wire_rounds(m, wm, s, ws, clock, up_ms=3.0, down_ms=3.0, n=100)
    old = wm.sent[0] if wm.sent else None
    m.send(reference())
    first = wm.sent.pop()
    _wire_rounds(m, wm, s, ws, clock, up_ms=3.0, down_ms=3.0, n=100)  # 100 newer ones
    before = s.delay_snapshot(fresh=True)["in"]
    ws.inbox.append(first)  # a genuine datagram, 1 s old, beyond the replay window
    assert s.poll() == []
    assert s.stats.rejected["stale"] == 1
    after = s.delay_snapshot(fresh=True)["in"]
    assert after["samples"] == before["samples"] and old is None
    s.send(state())
    from common.link.codec import decode
    echoed = decode(ws.sent[-1], KEY).header.echo_stamp_ns
    assert echoed != decode(first, KEY).header.stamp_ns


def test_a_keyed_slave_counts_references_that_do_not_echo_it_as_unconfirmed() -> None:
    """With ``confirmed_only`` (the slave with a key, as ``from_config`` builds it) a
    reference of the current master session that does not echo the slave's session is
    counted under one reason, ``unconfirmed``, and is not handed on; once the master has
    heard the slave its references are used."""
    m, wm, _, _, clock = fake_pair()
    ws = Wire()
    s = LinkEndpoint(ws, sender_id="slave", sends=MessageType.STATE, key=KEY, clock=clock,
                     confirmed_only=True)
    for _ in range(3):
        m.send(reference())  # the master has not heard the slave: es = 0
    ws.inbox += wm.sent
    assert s.poll() == []
    assert s.stats.rejected == {"unconfirmed": 3} and s.stats.accepted == 0
    s.send(state())
    wm.inbox.append(ws.sent[-1])
    assert len(m.poll()) == 1
    m.send(reference())
    ws.inbox.append(wm.sent[-1])
    got = s.poll()
    assert len(got) == 1 and got[0].confirmed
    from dataclasses import replace

    for key, role, want in ((KEY, "slave", True), (None, "slave", False), (KEY, "master", False)):
        cfg = replace(LinkConfig(), master_port=_free_udp_port(), slave_port=_free_udp_port(),
                      key=key)
        with LinkEndpoint.from_config(cfg, role) as ep:  # type: ignore[arg-type]
            assert ep.confirmed_only is want, (key, role)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sk:
        sk.bind(("127.0.0.1", 0))
        return int(sk.getsockname()[1])


def test_over_zenoh_scans_go_at_the_lowest_data_priority_and_the_rest_at_real_time() -> None:
    """Scans are the first thing to wait under congestion: over Zenoh the endpoint sends
    them on a second publisher of the same key at ``DATA_LOW`` (batched), references and
    states on the express ``REAL_TIME`` one; both reach the other side."""
    import zenoh

    from tests.support.scan_factories import lidar_chunks

    master, slave = _pair("zenoh")
    try:
        _connect(master, slave)
        ts = slave.transport
        assert isinstance(ts, ZenohTransport)
        assert ts._pub.priority == zenoh.Priority.REAL_TIME
        assert ts._bulk_pub.priority == zenoh.Priority.DATA_LOW
        bulk: list[int] = []
        real_bulk = ts.send_bulk

        def counting(data: bytes) -> bool:
            bulk.append(len(data))
            return real_bulk(data)

        ts.send_bulk = counting  # type: ignore[method-assign]
        chunks = lidar_chunks()
        for c in chunks:
            assert slave.send_scan(c) > 0
        slave.send(state())
        assert len(bulk) == len(chunks)  # the state did not go the bulk way
        deadline = time.monotonic() + 5.0
        while master.scan_snapshot()["chunks_received"] < len(chunks):
            assert time.monotonic() < deadline, master.scan_snapshot()
            master.wait(0.05)
            master.poll()
        assert [len(s.ranges_m) for s in master.drain_scans()] == [2880]
    finally:
        master.close()
        slave.close()


def test_a_datagram_read_late_keeps_the_time_it_arrived_and_its_true_delay() -> None:
    """The kernel stamps each datagram as it lands (SO_TIMESTAMPNS): a receiver that gets
    to its socket 80 ms late still measures the link's delay and the wait in its echo,
    not its own lateness."""
    master, slave = _pair("udp")
    try:
        assert isinstance(slave.transport, UdpTransport) and slave.transport.rx_stamps
        _connect(master, slave)
        _exchange(master, slave, 20)  # the clock offsets settle (one shared clock here)
        sent = master.send(reference()).header.stamp_ns
        time.sleep(0.08)              # the slave's loop is busy elsewhere
        before_poll = time.monotonic_ns()
        (rx,) = slave.poll()
        assert rx.arrival_ns - sent < 5_000_000, (rx.arrival_ns - sent) / 1e6
        assert before_poll - rx.arrival_ns > 70_000_000
        assert rx.one_way_ns is not None and rx.one_way_ns < 5_000_000, rx.one_way_ns / 1e6
        # the echo says the datagram waited ~80 ms at the slave: the master's RTT is the
        # network's, not the network's plus the slave's lateness
        slave.send(state())
        master.wait(0.5)
        (back,) = master.poll()
        assert back.header.echo_hold_ns > 70_000_000
        rtt = back.arrival_ns - back.header.echo_stamp_ns - back.header.echo_hold_ns
        assert 0 <= rtt < 5_000_000, rtt / 1e6
    finally:
        master.close()
        slave.close()


def test_kernel_stamps_from_a_stepped_wall_clock_are_not_believed() -> None:
    from common.link.transport import kernel_stamp_to_monotonic_ns

    now = 50_000_000_000
    def anc(realtime_ns: int) -> list[tuple[int, int, bytes]]:
        sec, nsec = divmod(realtime_ns, 1_000_000_000)
        return [(socket.SOL_SOCKET, 35, struct.pack("@qq", sec, nsec))]
    offset = 1_700_000_000 * 1_000_000_000  # realtime − monotonic
    assert kernel_stamp_to_monotonic_ns(anc(offset + now - 3_000_000), offset, now) == \
        now - 3_000_000
    assert kernel_stamp_to_monotonic_ns(anc(offset + now + 1_000_000), offset, now) is None
    assert kernel_stamp_to_monotonic_ns(anc(offset + now - 11_000_000_000), offset, now) is None
    assert kernel_stamp_to_monotonic_ns([], offset, now) is None
