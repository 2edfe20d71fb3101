"""One side of the link: transport + codec + key + replay window + statistics.

:class:`LinkEndpoint` is what the master and slave processes use::

    with LinkEndpoint.from_config(cfg, role="master") as link:
        while running:                                  # the 100-500 Hz loop
            for rx in link.poll():                      # never blocks, never raises
                phantom = rx.payload                    # a StateReport
            link.send(Reference(xi_v, xi_dot_v, q_v, q_vpsi, Command.NONE, n_cmd))
            ui.show(link.snapshot())                    # RTT, loss, rejects…

``send`` fills the envelope (session, sequence number, send stamp, echo of the last
accepted peer stamp and how long it was held). ``poll`` drains the transport and returns
the accepted messages in arrival order; every other datagram is counted by reason in
:attr:`LinkEndpoint.stats`, with at most one warning per reason per
``reject_log_interval_s`` (giving the count since the previous warning).

Delay knowledge (design §9): every accepted datagram that echoes this endpoint's stamp
is one NTP exchange for :attr:`LinkEndpoint.timesync` (:mod:`common.link.clock`), so each
received datagram carries its send time in the local clock and its one-way delay
(:attr:`Received.sent_local_ns`, :attr:`Received.one_way_ns`), and the one-way delays of
both directions are kept (:attr:`delay_in`, :attr:`delay_out`). With the playout buffer
on (:mod:`common.link.playout`), ``poll`` returns messages at their send time + H, in
sequence order, and a reordered datagram is used if it is still in time;
:attr:`Received.recv_ns` is then the release time (:attr:`Received.arrival_ns` the
arrival).
"""

from __future__ import annotations

import logging
import secrets
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Self

from common.link.clock import (
    ArtificialClock,
    ClockEstimator,
    ClockMode,
    DelayWindow,
    TimesyncSample,
    from_monotonic,
    link_clock,
)
from common.link.codec import Rejected, check_key, decode, encode
from common.link.config import ROLES, LinkConfig, Role, make_transport
from common.link.playout import PlayoutBuffer, PlayoutConfig
from common.link.protocol import (
    MAX_DATAGRAM_BYTES,
    RECEIVED_TYPES,
    Header,
    Message,
    MessageType,
    Payload,
    ScanChunk,
    check_header,
    message_type,
)
from common.link.scan_assembly import ScanAssembler
from common.link.sequence import SequenceFilter, Verdict
from common.link.stats import LinkStats
from common.link.transport import MAX_POLL, ClosedOnExit, Transport
from common.world.sensor import Scan

log = logging.getLogger(__name__)

_MAX_RTT_NS = 60 * 10**9


@dataclass(frozen=True)
class Received:
    """One accepted message and when it arrived.

    ``confirmed``: the message echoes this endpoint's current session id, so it was made
    by a peer that has heard this very process (a recording replayed from before this
    process started cannot be confirmed). With an HMAC key, act on commands only when
    confirmed; without a key nothing is authenticated anyway.
    """

    message: Message
    recv_ns: int
    confirmed: bool
    arrival_ns: int | None = None
    """When the datagram arrived (``recv_ns`` is when it was handed out: later when the
    playout buffer held it)."""
    sent_local_ns: int | None = None
    """The peer's send stamp in this endpoint's clock (None while the offset is unknown)."""
    one_way_ns: int | None = None
    """Arrival minus :attr:`sent_local_ns`: this datagram's one-way delay (local clock)."""

    @property
    def header(self) -> Header:
        return self.message.header

    @property
    def payload(self) -> Payload:
        return self.message.payload

    @property
    def age_ns(self) -> int:
        """Receive time minus the peer's send stamp: the one-way delay on one host."""
        return self.recv_ns - self.message.header.stamp_ns

    @property
    def sent_ns(self) -> int:
        """The send time in the local clock when known, else the raw peer stamp."""
        return self.message.header.stamp_ns if self.sent_local_ns is None \
            else self.sent_local_ns


def new_session_id() -> int:
    """A random non-zero 64-bit session id."""
    return secrets.randbits(64) or 1


class LinkEndpoint(ClosedOnExit):
    """Send one payload type, receive the other, over any :class:`Transport`.

    Single-threaded by design: call ``send``/``poll`` from the control loop only.

    ``sends``: the type this side sends (the master sends references, the slave state
    reports); it accepts only the other type. ``accept_from``: if given, the only sender id
    accepted ("unknown_sender" otherwise). ``clock``: injectable for tests.
    """

    def __init__(self, transport: Transport, *, sender_id: str, sends: MessageType,
                 key: bytes | None = None, max_datagram_bytes: int = MAX_DATAGRAM_BYTES,
                 accept_from: str | None = None, rtt_window: int = 256,
                 reject_log_interval_s: float = 5.0,
                 clock: Callable[[], int] = time.monotonic_ns,
                 session: int | None = None, clock_mode: ClockMode = "estimate",
                 clock_window_s: float = 30.0, clock_bin_s: float = 1.0,
                 playout: PlayoutConfig | None = None,
                 confirmed_only: bool = False) -> None:
        self.transport = transport
        # use only messages that echo this endpoint's session (the slave with a key:
        # genuine datagrams recorded before it started cannot steer it); the others are
        # counted as "unconfirmed" and feed nothing (no failsafe timer, no playout)
        self.confirmed_only = confirmed_only
        self.sender_id = sender_id
        self.sends = MessageType(sends)
        # the master takes state reports and scans (v4), the slave references
        self.expects = RECEIVED_TYPES[MessageType.STATE if self.sends is MessageType.REFERENCE
                                      else MessageType.REFERENCE]
        self.key = check_key(key)
        self.max_datagram_bytes = max_datagram_bytes
        self.accept_from = accept_from
        self.session = new_session_id() if session is None else session
        self.stats = LinkStats(window=rtt_window)
        self.filter = SequenceFilter()
        # scans (v4): their own sequence stream, in the session of the sender's state
        # (PROTOCOL.md §5), rebuilt into Scan objects for drain_scans()
        self.scan_filter = SequenceFilter()
        self.scans = ScanAssembler()
        self.scan_bytes_received = 0
        self.scan_chunks_received = 0  # datagrams decoded as far as their type: scan
        self.scan_chunks_rejected = 0
        self.scan_bytes_sent = 0
        self.scan_chunks_sent = 0
        self.scan_send_errors = 0
        self._scan_seq = 0
        self._clock = clock
        self._from_monotonic = from_monotonic(clock)
        self.timesync = ClockEstimator(clock_mode, window_s=clock_window_s, bin_s=clock_bin_s)
        # recent = median of the last 0.25 s: follows a step of the delay within 0.5 s
        self.delay_in = DelayWindow(0.25)   # peer → this endpoint, per received datagram
        self.delay_out = DelayWindow(0.25)  # this endpoint → peer, from the echoes
        self.playout: PlayoutBuffer[Received] = PlayoutBuffer(
            playout or PlayoutConfig(mode="off"), stamp=_released_at)
        #: ``[link] playout = "timeline"``: every genuine datagram of the peer's session as
        #: it arrives, those overtaken in the network and those the buffer holds too (the
        #: slave's reference timeline drains it, common.link.timeline)
        self.arrivals: deque[Received] | None = (
            deque(maxlen=4096) if playout is not None and playout.mode == "timeline" else None)
        self._seq = 0
        self._peer_stamp = 0
        self._peer_recv_ns = 0
        self._peer_session = 0
        self._last_echo = 0
        self._latest: Received | None = None
        self._log_interval_ns = int(reject_log_interval_s * 1e9)
        self._log_state: dict[str, list[int]] = {}  # reason -> [last log ns, count since]
        # Refuse a header we could not send (bad sender id) now, not in the 100 Hz loop.
        if check_header(Header(sender_id, self.session, 1, 0)) is not None:
            raise ValueError(f"sender_id must be 1-16 letters, digits, '_', '.' or '-', and "
                             f"session non-zero; got {sender_id!r}, {self.session}")

    @classmethod
    def from_config(cls, cfg: LinkConfig, role: Role, *, sender_id: str | None = None,
                    peer_port: int | None = None, accept_from: str | None = None) -> Self:
        """The endpoint of ``role`` with its transport, key and limits from ``cfg``."""
        if role not in ROLES:
            raise ValueError(f"role must be 'master' or 'slave', got {role!r}")
        transport = make_transport(cfg, role, peer_port=peer_port)
        test = cfg.test_clock_role in ("both", role)
        return cls(
            transport, sender_id=sender_id or role,
            sends=MessageType.REFERENCE if role == "master" else MessageType.STATE,
            key=cfg.key, max_datagram_bytes=cfg.max_datagram_bytes,
            accept_from=accept_from, rtt_window=cfg.rtt_window,
            reject_log_interval_s=cfg.reject_log_interval_s,
            clock=link_clock(cfg.clock, test_offset_s=cfg.test_clock_offset_s if test else 0.0,
                             test_skew_ppm=cfg.test_clock_skew_ppm if test else 0.0),
            clock_mode=cfg.clock, clock_window_s=cfg.clock_window_s,
            clock_bin_s=cfg.clock_bin_s,
            # the timeline is the slave's; a master with it holds no report (design §9)
            playout=(replace(cfg.playout, mode="off")
                     if role == "master" and cfg.playout.mode == "timeline" else cfg.playout),
            confirmed_only=role == "slave" and cfg.key is not None,
        )

    def now_ns(self) -> int:
        """This endpoint's clock (the one its stamps and receive times are in)."""
        return self._clock()

    # -- sending -------------------------------------------------------------------------
    def send(self, payload: Payload) -> Message:
        """Wrap ``payload`` in a fresh envelope, encode and send it; returns the message.

        Raises :class:`Rejected` if the payload is invalid (NaN, non-unit quaternion…):
        that is a bug or a diverged simulation on this side, never a network condition.
        """
        if message_type(payload) is not self.sends:
            raise TypeError(f"this endpoint sends {self.sends.value} messages, "
                            f"not {type(payload).__name__}")
        now = self._clock()
        hold = now - self._peer_recv_ns if self._peer_stamp else 0
        msg = Message(
            Header(self.sender_id, self.session, self._seq + 1, now, self._peer_stamp,
                   max(0, hold), self._peer_session),
            payload,
        )
        data = encode(msg, self.key, max_bytes=self.max_datagram_bytes)
        self._seq += 1  # only once encoded: a refused payload leaves no gap at the peer
        if self.transport.send(data):
            self.stats.on_sent(len(data))
        else:  # dropped before the wire (the peer sees a gap): not sent, not its bytes
            self.stats.on_send_error()
        return msg

    def send_scan(self, chunk: ScanChunk) -> int:
        """Send one scan chunk (v4) in the scans' own sequence stream, with the same
        envelope, echo and trailer as a state; the bytes handed to the network (0 if the
        transport dropped it). :class:`Rejected` for an invalid chunk, as :meth:`send`."""
        now = self._clock()
        hold = now - self._peer_recv_ns if self._peer_stamp else 0
        msg = Message(Header(self.sender_id, self.session, self._scan_seq + 1, now,
                             self._peer_stamp, max(0, hold), self._peer_session), chunk)
        data = encode(msg, self.key, max_bytes=self.max_datagram_bytes)
        self._scan_seq += 1
        # a transport with priorities sends the scans behind everything else
        send = getattr(self.transport, "send_bulk", self.transport.send)
        if not send(data):
            self.scan_send_errors += 1
            return 0
        self.scan_chunks_sent += 1
        self.scan_bytes_sent += len(data)
        return len(data)

    # -- receiving -----------------------------------------------------------------------
    def poll(self, max_items: int = MAX_POLL) -> list[Received]:
        """Drain the transport; the accepted messages in arrival order (maybe none)."""
        stamped = getattr(self.transport, "poll_stamped", None)
        if stamped is not None and self._from_monotonic is not None:
            # when the datagram arrived, not when this loop got to it (kernel stamps)
            # (the transport keeps a stamp only if it is not after its poll, so it is not
            # after this clock's now either)
            for data, rx_ns in stamped(max_items):
                self._receive(data, self._clock() if rx_ns is None
                              else self._from_monotonic(rx_ns))
        else:
            for data in self.transport.poll(max_items):
                self._receive(data, self._clock())
        out = self.playout.release(self._clock())
        if out:
            self._latest = out[-1]
        return out

    def _receive(self, data: bytes, now: int) -> Received | None:
        self.stats.on_received(len(data))
        try:
            msg = decode(data, self.key, max_bytes=self.max_datagram_bytes,
                         expect=self.expects)
        except Rejected as exc:
            if exc.mtype is MessageType.SCAN:
                self._count_scan(len(data), rejected=True)
            self._reject(exc.reason, exc.detail, now)
            return None
        except Exception as exc:  # a codec bug must not stop the control loop
            if not self.stats.rejected["internal"]:  # traceback once, then rate-limited
                log.exception("link: decode raised %s; counted as 'internal'",
                              type(exc).__name__)
            self._reject("internal", repr(exc), now)
            return None
        h = msg.header
        if self.accept_from is not None and h.sender != self.accept_from:
            self._reject("unknown_sender", h.sender, now)
            return None
        if isinstance(msg.payload, ScanChunk):
            self._receive_scan(h, msg.payload, len(data), now)
            return None
        res = self.filter.check(h.sender, h.session, h.seq,
                                may_switch=h.echo_session == self.session)
        v = res.verdict
        new_session = v is Verdict.NEW_SESSION
        confirmed = h.echo_session == self.session
        if new_session:
            log.info("link: %s session %016x from %s", "new" if self._peer_session else "first",
                     h.session, h.sender)
            self.timesync.reset()
            self.playout.reset_session()
        # genuine: new, or overtaken in the network (reordered: inside the replay window
        # and never seen). Not a duplicate, and not an old datagram replayed from beyond
        # the window, whose age would pollute the delays, the echo and the clock.
        genuine = v.accepted or (v is Verdict.STALE and res.reordered)
        if genuine and confirmed and h.echo_stamp_ns:
            rtt = now - h.echo_stamp_ns - h.echo_hold_ns
            if 0 <= rtt < _MAX_RTT_NS:
                self._timesync(h, now)  # every datagram is one exchange
                if v.accepted and h.echo_stamp_ns != self._last_echo:
                    self._last_echo = h.echo_stamp_ns
                    self.stats.on_rtt(rtt)  # one RTT sample per distinct echo, as before
        # the one-way delay of every genuine datagram of the current session, the late
        # ones included (leaving them out would hide the tail the playout must cover)
        sent = one_way = None
        if genuine:
            sent = self.timesync.to_local(h.stamp_ns)
            one_way = None if sent is None else now - sent
            if one_way is not None:
                # the buffer starts on the first offset estimate (its times and H move
                # together, so a rough offset only shifts them); the statistics wait
                # until the estimate has settled
                self.playout.observe(now, one_way)
                if self.timesync.settled:
                    self.delay_in.add(now, one_way)
        if self.arrivals is not None and genuine and (confirmed or not self.confirmed_only):
            self.arrivals.append(Received(msg, now, confirmed, arrival_ns=now,
                                          sent_local_ns=sent, one_way_ns=one_way))
        # A reordered datagram is stale for a receiver that uses each datagram on arrival;
        # the playout buffer can still use it if nothing newer has been released.
        in_time = v is Verdict.STALE and res.reordered and self.playout.admit(h.seq)
        if not v.accepted and not in_time:
            if genuine:
                self._echo(h, now)
            self._reject(v.value, f"{h.sender} seq {h.seq}", now, reordered=res.reordered)
            return None
        if self.confirmed_only and not confirmed:
            self._echo(h, now)  # the peer learns our session from our echo of its own
            self._reject("unconfirmed", f"{h.sender} seq {h.seq} echoes "
                         f"{h.echo_session:016x}, not this side's session", now)
            return None
        if in_time:
            self.stats.on_reordered_used(now)
        else:
            self.stats.on_accepted(h.stamp_ns, now, gap=res.gap, new_session=new_session)
        self._echo(h, now)
        rx = Received(msg, now, confirmed, arrival_ns=now, sent_local_ns=sent,
                      one_way_ns=one_way)
        self.playout.offer(rx, h.seq, sent, now)
        return rx

    def _receive_scan(self, h: Header, chunk: ScanChunk, nbytes: int, now: int) -> None:
        """A scan chunk (PROTOCOL.md §5): used only in the sender's current session (its
        state opened it: a scan never opens or switches one), once, in the order of its
        own sequence stream; it feeds no RTT, clock, playout or failsafe timer."""
        current = self.filter.session_of(h.sender)
        if h.session != current:
            retired = self.filter.was_replaced(h.sender, h.session)
            self._reject_scan("old_session" if retired else "unconfirmed_session",
                              f"scan from {h.sender} session {h.session:016x}", nbytes, now)
            return
        v = self.scan_filter.check(h.sender, h.session, h.seq).verdict
        if not v.accepted:
            self._reject_scan(v.value, f"scan from {h.sender} seq {h.seq}", nbytes, now)
            return
        try:
            self.scans.add(chunk, now, self._local_s)
        except Rejected as exc:
            self._reject_scan(exc.reason, exc.detail, nbytes, now)
            return
        self._count_scan(nbytes, rejected=False)

    def _count_scan(self, nbytes: int, *, rejected: bool) -> None:
        self.scan_chunks_received += 1
        self.scan_bytes_received += nbytes
        self.scan_chunks_rejected += rejected

    def _reject_scan(self, reason: str, detail: str, nbytes: int, now: int) -> None:
        self._count_scan(nbytes, rejected=True)
        self._reject(reason, detail, now)

    def _local_s(self, stamp_ns: int) -> float:
        """A peer stamp on this endpoint's clock (s), or as it is while the offset is
        unknown."""
        local = self.timesync.to_local(stamp_ns)
        return (stamp_ns if local is None else local) / 1e9

    def drain_scans(self) -> list[Scan]:
        """The scans rebuilt from the peer's chunks since the last call, oldest first
        (bounded: when nobody drains, the oldest are dropped and counted)."""
        return self.scans.drain(self._clock())

    def scan_snapshot(self) -> dict[str, Any]:
        """Scan chunks and bytes received and sent, the assembler's counts (JSON-ready)."""
        return {"chunks_received": self.scan_chunks_received,
                "chunks_rejected": self.scan_chunks_rejected,
                "bytes_received": self.scan_bytes_received,
                "chunks_sent": self.scan_chunks_sent, "bytes_sent": self.scan_bytes_sent,
                "send_errors": self.scan_send_errors, **self.scans.counts.as_dict()}

    def _echo(self, h: Header, now: int) -> None:
        """Echo the most recently *arrived* genuine datagram (not the newest by sequence
        number): under jitter the newest is mostly one that came early, so its echoes
        would make the peer's RTT and one-way delays look shorter than they are."""
        self._peer_stamp, self._peer_recv_ns, self._peer_session = h.stamp_ns, now, h.session

    def _timesync(self, h: Header, now: int) -> None:
        """One NTP exchange: t1 our echoed stamp, t2 = t3 − hold, t3 the peer's stamp,
        t4 now; then the one-way delay of our echoed datagram (design §9)."""
        s = TimesyncSample(h.echo_stamp_ns, h.stamp_ns - h.echo_hold_ns, h.stamp_ns, now)
        if self.timesync.add(s):
            theta = self.timesync.offset_ns(now)
            if theta is not None and self.timesync.settled:
                self.delay_out.add(now, round(s.t2_ns - theta - s.t1_ns))

    def _reject(self, reason: str, detail: str, now: int, *, reordered: bool = False) -> None:
        self.stats.on_rejected(reason, reordered=reordered)
        st = self._log_state.setdefault(reason, [now - self._log_interval_ns - 1, 0])
        st[1] += 1
        if now - st[0] > self._log_interval_ns:
            lvl = logging.DEBUG if reason in ("stale", "duplicate") else logging.WARNING
            log.log(lvl, "link %s: rejected %d datagram(s) as %s since last report (e.g. %s)",
                    self.sender_id, st[1], reason, detail[:80] or "-")
            st[0], st[1] = now, 0

    # -- reading state -------------------------------------------------------------------
    def latest(self) -> Received | None:
        """The last accepted message (None before the first)."""
        return self._latest

    def since_last_valid_s(self) -> float | None:
        """Seconds since the last accepted message (None if none yet): the failsafe input."""
        return self.stats.since_last_valid_s(self._clock())

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for a pending datagram or for the next playout time
        (for loops with nothing to do); True if :meth:`poll` has something to do."""
        due = self.playout.next_due_ns()
        if due is not None:
            left = (due - self._clock()) / 1e9
            if left <= 0.0:
                return True
            if left < timeout_s:
                return self.transport.wait(left) or True
        return self.transport.wait(timeout_s)

    def snapshot(self) -> dict[str, Any]:
        """Link statistics plus transport counters and identity, JSON-ready."""
        snap = self.stats.snapshot(self._clock())
        snap["transport"] = self.transport.counters()
        snap["sender_id"] = self.sender_id
        snap["session"] = f"{self.session:016x}"
        snap["authenticated"] = self.key is not None
        snap["delay"] = self.delay_snapshot()
        snap["scan"] = self.scan_snapshot()
        return snap

    def delay_brief(self) -> dict[str, Any]:
        """The few delay figures a page or a 10 Hz log channel needs (cheap)."""
        now = self._clock()
        theta = self.timesync.offset_ns(now)
        est = self.timesync.estimate()
        pb = self.playout
        return {
            "offset_ms": None if theta is None else theta / 1e6,
            "skew_ppm": None if est is None else est.skew_ppm,
            "one_way_in_ms": self.delay_in.recent_ms(now),
            "one_way_out_ms": self.delay_out.recent_ms(now),
            "playout_active": pb.active,
            "playout_ms": pb.H_ns / 1e6 if pb.active and pb.H_ns is not None else None,
            "late_fraction": pb.counts.late_fraction,
            "jitter_spread_ms": None if pb.spread_ns is None else pb.spread_ns / 1e6,
            "now_ns": now,
        }

    def delay_snapshot(self, *, fresh: bool = False) -> dict[str, Any]:
        """Clock offset, one-way delays both ways and the playout buffer (JSON-ready).

        ``in`` is peer → this endpoint (the master's down-link), ``out`` this endpoint →
        peer; ``offset_ms`` is the peer's clock minus this one's, as in use (0 in the
        ``shared`` and ``synced`` modes), ``measured_offset_ms`` what the stamps say.
        """
        now = self._clock()
        est, meas = self.timesync.estimate(), self.timesync.measured()
        theta = self.timesync.offset_ns(now)

        def window(w: DelayWindow) -> dict[str, Any]:
            return {"recent_ms": w.recent_ms(now), "last_ms": w.last_ms(),
                    "p50_ms": w.percentile_ms(50, fresh=fresh),
                    "p99_ms": w.percentile_ms(99, fresh=fresh), "samples": w.count}

        clk = self._clock
        return {
            "clock": self.timesync.mode,
            "offset_ms": None if theta is None else theta / 1e6,
            "skew_ppm": None if est is None else est.skew_ppm,
            "measured_offset_ms": None if meas is None else meas.offset_at(now) / 1e6,
            "rtt_min_ms": None if meas is None else meas.rtt_min_ns / 1e6,
            "clock_samples": self.timesync.samples,
            "clock_resets": self.timesync.resets,
            "now_ns": now,
            "test_clock": clk.describe() if isinstance(clk, ArtificialClock) else None,
            "in": window(self.delay_in),
            "out": window(self.delay_out),
            "playout": self.playout.snapshot(),
        }

    def close(self) -> None:
        self.transport.close()


def _released_at(rx: Received, t_ns: int) -> Received:
    """A held message as handed out at ``t_ns`` (its release time)."""
    return replace(rx, recv_ns=t_ns)
