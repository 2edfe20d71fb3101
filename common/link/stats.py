"""Link statistics: counts, loss, reordering, RTT, one-way delay and jitter.

One :class:`LinkStats` per endpoint, fed by :class:`common.link.endpoint.LinkEndpoint`.
Definitions:

* ``lost``: sequence numbers skipped by accepted messages, minus those that turned up
  later (reordered). A reordered datagram is still *dropped* (the newer one won).
* ``rtt``: from the echo in each peer message, RTT = t_recv − echo_stamp − echo_hold,
  i.e. the time on the wire both ways, without the time the peer held our stamp before
  its next send. One sample per distinct echo; p50/p99 over a rolling window.
* ``one_way``: t_recv − peer send stamp. Both are ``time.monotonic_ns()``, which on one
  Linux host is the same clock for every process (CLOCK_MONOTONIC), so on one machine
  this is exact; across machines it is meaningless, use ``one_way_rtt_half_ms``.
* ``jitter``: RFC 3550 §6.4.1 interarrival jitter, J += (|D| − J)/16 with D the change
  in transit time between consecutive accepted messages (clock offsets cancel).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from common.stats import RollingWindow


def _ms(ns: float) -> float:
    return float(ns) / 1e6


class LinkStats:
    """Running statistics of one endpoint; :meth:`snapshot` gives a JSON-ready dict."""

    def __init__(self, window: int = 256) -> None:
        self.sent = 0
        self.bytes_sent = 0
        self.send_errors = 0
        self.received = 0
        self.bytes_received = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.gaps = 0
        self.reordered = 0
        self.duplicates = 0
        self.sessions = 0
        self.last_valid_ns: int | None = None
        self.jitter_ns = 0.0
        self._last_transit: int | None = None
        self._rtt = RollingWindow(window)  # ns
        self._one_way = RollingWindow(window)  # ns

    # -- feeding -----------------------------------------------------------------
    def on_sent(self, nbytes: int) -> None:
        self.sent += 1
        self.bytes_sent += nbytes

    def on_send_error(self) -> None:
        self.send_errors += 1

    def on_received(self, nbytes: int) -> None:
        self.received += 1
        self.bytes_received += nbytes

    def on_rejected(self, reason: str, *, reordered: bool = False) -> None:
        self.rejected[reason] += 1
        if reason == "duplicate":
            self.duplicates += 1
        if reordered:
            self.reordered += 1

    def on_accepted(self, stamp_ns: int, recv_ns: int, *, gap: int, new_session: bool) -> None:
        self.accepted += 1
        self.gaps += gap
        self.last_valid_ns = recv_ns
        transit = recv_ns - stamp_ns
        if new_session:
            self.sessions += 1
            self._last_transit = None
        if self._last_transit is not None:
            d = abs(transit - self._last_transit)
            self.jitter_ns += (d - self.jitter_ns) / 16.0
        self._last_transit = transit
        self._one_way.append(transit)

    def on_reordered_used(self, recv_ns: int) -> None:
        """A reordered datagram the playout buffer still uses: accepted, and reordered."""
        self.accepted += 1
        self.reordered += 1
        self.last_valid_ns = recv_ns

    def on_rtt(self, rtt_ns: int) -> None:
        self._rtt.append(rtt_ns)

    # -- reading -----------------------------------------------------------------
    @property
    def lost(self) -> int:
        return max(0, self.gaps - self.reordered)

    @property
    def rtt_samples(self) -> int:
        return len(self._rtt)

    def rtt_ms(self, percentile: float = 50.0) -> float | None:
        """RTT percentile over the rolling window, in ms (None before the first sample)."""
        p = self._rtt.percentile(percentile)
        return None if p is None else _ms(p)

    def one_way_ms(self, percentile: float = 50.0) -> float | None:
        """Receive minus send stamp percentile (exact on one host), in ms."""
        p = self._one_way.percentile(percentile)
        return None if p is None else _ms(p)

    def since_last_valid_s(self, now_ns: int) -> float | None:
        """Seconds since the last accepted message (None if none yet)."""
        return None if self.last_valid_ns is None else (now_ns - self.last_valid_ns) / 1e9

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        """Everything above as plain ints, floats, None and dicts (JSON-ready)."""
        rtt50 = self.rtt_ms(50)
        expected = self.accepted + self.lost
        return {
            "sent": self.sent,
            "bytes_sent": self.bytes_sent,
            "send_errors": self.send_errors,
            "received": self.received,
            "bytes_received": self.bytes_received,
            "accepted": self.accepted,
            "rejected": sum(self.rejected.values()),
            "rejected_by_reason": dict(sorted(self.rejected.items())),
            "lost": self.lost,
            "loss_ratio": (self.lost / expected) if expected else 0.0,
            "reordered": self.reordered,
            "duplicates": self.duplicates,
            "sessions": self.sessions,
            "rtt_samples": self.rtt_samples,
            "rtt_ms_last": None if self._rtt.last is None else _ms(self._rtt.last),
            "rtt_ms_p50": rtt50,
            "rtt_ms_p99": self.rtt_ms(99),
            "one_way_ms_p50": self.one_way_ms(50),
            "one_way_ms_p99": self.one_way_ms(99),
            "one_way_rtt_half_ms": None if rtt50 is None else rtt50 / 2.0,
            "jitter_ms": _ms(self.jitter_ns),
            "since_last_valid_s": self.since_last_valid_s(now_ns),
        }
