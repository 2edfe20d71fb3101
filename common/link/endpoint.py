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
"""

from __future__ import annotations

import logging
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

from common.link.codec import Rejected, check_key, decode, encode
from common.link.config import ROLES, LinkConfig, Role, make_transport
from common.link.protocol import (
    MAX_DATAGRAM_BYTES,
    Header,
    Message,
    MessageType,
    Payload,
    check_header,
    message_type,
)
from common.link.sequence import SequenceFilter, Verdict
from common.link.stats import LinkStats
from common.link.transport import MAX_POLL, Transport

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


def new_session_id() -> int:
    """A random non-zero 64-bit session id."""
    return secrets.randbits(64) or 1


class LinkEndpoint:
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
                 session: int | None = None) -> None:
        self.transport = transport
        self.sender_id = sender_id
        self.sends = MessageType(sends)
        self.expects = (MessageType.STATE if self.sends is MessageType.REFERENCE
                        else MessageType.REFERENCE)
        self.key = check_key(key)
        self.max_datagram_bytes = max_datagram_bytes
        self.accept_from = accept_from
        self.session = new_session_id() if session is None else session
        self.stats = LinkStats(window=rtt_window)
        self.filter = SequenceFilter()
        self._clock = clock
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
        return cls(
            transport, sender_id=sender_id or role,
            sends=MessageType.REFERENCE if role == "master" else MessageType.STATE,
            key=cfg.key, max_datagram_bytes=cfg.max_datagram_bytes,
            accept_from=accept_from, rtt_window=cfg.rtt_window,
            reject_log_interval_s=cfg.reject_log_interval_s,
        )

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
        self.transport.send(data)
        self.stats.on_sent(len(data))
        return msg

    # -- receiving -----------------------------------------------------------------------
    def poll(self, max_items: int = MAX_POLL) -> list[Received]:
        """Drain the transport; the accepted messages in arrival order (maybe none)."""
        out: list[Received] = []
        for data in self.transport.poll(max_items):
            rx = self._receive(data, self._clock())
            if rx is not None:
                out.append(rx)
        return out

    def _receive(self, data: bytes, now: int) -> Received | None:
        self.stats.on_received(len(data))
        try:
            msg = decode(data, self.key, max_bytes=self.max_datagram_bytes,
                         expect=self.expects)
        except Rejected as exc:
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
        res = self.filter.check(h.sender, h.session, h.seq,
                                may_switch=h.echo_session == self.session)
        if not res.verdict.accepted:
            self._reject(res.verdict.value, f"{h.sender} seq {h.seq}", now,
                         reordered=res.reordered)
            return None
        new_session = res.verdict is Verdict.NEW_SESSION
        if new_session:
            log.info("link: %s session %016x from %s", "new" if self._peer_session else "first",
                     h.session, h.sender)
        self.stats.on_accepted(h.stamp_ns, now, gap=res.gap, new_session=new_session)
        confirmed = h.echo_session == self.session
        if confirmed and h.echo_stamp_ns and h.echo_stamp_ns != self._last_echo:
            self._last_echo = h.echo_stamp_ns
            rtt = now - h.echo_stamp_ns - h.echo_hold_ns
            if 0 <= rtt < _MAX_RTT_NS:
                self.stats.on_rtt(rtt)
        self._peer_stamp, self._peer_recv_ns, self._peer_session = h.stamp_ns, now, h.session
        rx = Received(msg, now, confirmed)
        self._latest = rx
        return rx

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
        """Block up to ``timeout_s`` for a pending datagram (for loops with nothing to do)."""
        return self.transport.wait(timeout_s)

    def snapshot(self) -> dict[str, Any]:
        """Link statistics plus transport counters and identity, JSON-ready."""
        snap = self.stats.snapshot(self._clock())
        snap["transport"] = self.transport.counters()
        snap["sender_id"] = self.sender_id
        snap["session"] = f"{self.session:016x}"
        snap["authenticated"] = self.key is not None
        return snap

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
