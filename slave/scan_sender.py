"""The slave's scans down the link (wire v4): budgeted, and always after the state.

:class:`ScanSender` takes each completed scan of the range sensor and sends it as
chunks (:func:`common.link.scans.chunk_scan`), within two rules:

* **the budget** ``[sensor] budget_bytes_per_s`` (40 kB/s): a token bucket filled at
  that rate, empty at the start and holding at most two scans or a quarter second of
  the budget, whichever is more. A scan goes only when the bucket holds an upper bound of
  its bytes (each chunk's payload, packed, and its envelope at its widest); otherwise the
  *whole scan* is left out and counted (``over_budget``). So over any interval from the
  start the bytes sent stay under the budget times the interval, and what is decimated
  is whole scans, in time: the map gets fewer scans, each complete, never a scan with
  holes in it. The ``scan2d`` and ``multiranger`` presets fit whole; ``lidar16``
  (about 89 kB/s) sends about 4 of its 10 scans a second;
* **priority**: chunks leave only right after a state report, ``chunks_per_state`` (1)
  of them: a chunk never stands between two states, so a state always meets a link
  that had a whole state period (10 ms) to drain whatever went before it, and a scan
  never delays a state send (at 100 states/s that is up to 100 chunks/s, ~90 kB/s:
  above any budget). A chunk the transport refuses (its buffer full: the link is
  congested) drops the rest of its scan and pauses the scans for ``pause_s``, as does
  a state report the transport refused; a scan completed while the previous one is
  still being sent is left out (``skipped_busy``: scans stay whole). Every dropped
  chunk is counted by cause;
* **the congestion response** (``[sensor] congestion``, on by default;
  :mod:`slave.scan_congestion`): each reference's echo of a state (:meth:`echoed`)
  measures the queue in front of the states; a chunk waits while it queues or while
  enough is in flight (:meth:`state_sent` marks what a later echo passes), chunks are
  paced at the scans' rate r, and r is cut on a standing queue and grown back on an
  empty one. So a queue beyond the host (a relay, a router: it drops, it never
  refuses) is seen before it overflows. Waits are counted by cause (``chunk_waits``).
  On a link that carries the states with room to spare, the scans take what is left
  and the states keep their rate (tests/slave/test_scan_sender.py).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

from common.link.codec import envelope_bytes
from common.link.protocol import MessageType, ScanChunk
from common.link.scans import (
    SCAN_DATAGRAM_BYTES,
    chunk_layout,
    chunk_of,
    description_id,
    description_of,
)
from common.world.sensor import Scan, SensorSpec
from slave.scan_congestion import ScanCongestionConfig, ScanRate, one_way_raw_ns

log = logging.getLogger(__name__)

#: Seconds of the budget the bucket holds at most (or two scans, if more).
BURST_S: Final = 0.25


@dataclass
class ScanSendCounts:
    """What became of the scans: offered by the sensor, sent whole, left out by the
    budget, during a pause or while the previous one was being sent, cut short (their
    remaining chunks dropped) by a refused send; pauses; chunks and bytes sent."""

    offered: int = 0
    sent: int = 0
    over_budget: int = 0
    cut_by_send: int = 0
    skipped_paused: int = 0
    skipped_busy: int = 0
    paused: int = 0
    held: dict[str, int] = field(default_factory=lambda: {
        "queueing": 0, "window": 0, "paced": 0})
    chunks_sent: int = 0
    chunks_dropped: dict[str, int] = field(default_factory=lambda: {
        "send_refused": 0, "paused": 0})
    bytes_sent: int = 0


class ScanSender:
    """Budget, chunk and send one sensor's scans (module docstring).

    ``sender_id`` and ``key``: the link's, to bound the envelope of each chunk."""

    def __init__(self, spec: SensorSpec, *, budget_bytes_per_s: float, sender_id: str,
                 key: bytes | None, max_datagram_bytes: int = SCAN_DATAGRAM_BYTES,
                 chunks_per_state: int = 1, pause_s: float = 0.2,
                 congestion: ScanCongestionConfig | None = None) -> None:
        if budget_bytes_per_s <= 0:
            raise ValueError(f"scan budget must be > 0 bytes/s, got {budget_bytes_per_s:g}")
        self.description = description_of(spec)
        self.description_id = description_id(self.description)
        self.budget_bytes_per_s = float(budget_bytes_per_s)
        self.envelope_bytes = envelope_bytes(sender_id, MessageType.SCAN, key)
        self.payload_room = max_datagram_bytes - self.envelope_bytes
        #: how each scan is cut (fixed per sensor), and the bytes of a scan at most
        self.layout = chunk_layout(self.description, self.description_id, self.payload_room)
        self.spans = self.layout.spans()
        self.scan_bytes = len(self.spans) * self.envelope_bytes + self.layout.payload_bytes()
        self.chunks_per_state = chunks_per_state
        self.pause_s = pause_s
        self.counts = ScanSendCounts()
        #: the delay-based congestion response (slave.scan_congestion); None: off
        #: a chunk's datagram at most (what the window and the gate budget per chunk)
        self.max_chunk_bytes = min(max_datagram_bytes, self.scan_bytes)
        self.rate = (ScanRate(self.budget_bytes_per_s, congestion, self.max_chunk_bytes)
                     if congestion is not None and congestion.congestion else None)
        self._t_next_chunk = -1.0
        self._tokens = 0.0
        self._capacity: float | None = None
        self._t_fill: float | None = None
        self._paused_until = -1.0
        # the scan being sent, its stamp map and the spans of its chunks still to go
        self._scan: Scan | None = None
        self._stamp: Callable[[float], int] = round
        self._queue: deque[tuple[int, int]] = deque()

    def offer(self, scan: Scan, t_s: float, stamp_ns: Callable[[float], int]) -> bool:
        """A completed scan at tick time ``t_s`` (the sensor's clock); ``stamp_ns`` maps
        that clock to the link's. True if it was queued to be sent."""
        self.counts.offered += 1
        self._fill(t_s)
        cost = float(self.scan_bytes)  # (chunks are made as they leave: no long tick)
        if self._capacity is None:
            self._capacity = max(2.0 * cost, BURST_S * self.budget_bytes_per_s)
        if t_s < self._paused_until:
            self.counts.skipped_paused += 1
            return False
        if self._queue:
            self.counts.skipped_busy += 1
            return False
        if cost > self._tokens:
            self.counts.over_budget += 1
            return False
        self._tokens -= cost
        self._scan, self._stamp = scan, stamp_ns
        self._queue.extend(self.spans)
        return True

    def send_due(self, t_s: float, send: Callable[[ScanChunk], int], *,
                 after_state: bool) -> int:
        """Every tick: on a tick whose state report was just sent (``after_state``), up
        to ``chunks_per_state`` queued chunks through ``send`` (the link's
        ``send_scan``: bytes handed to the network, 0 if refused); on any other tick
        nothing. Returns the chunks sent."""
        if not self._queue or not after_state:
            return 0
        if t_s < self._paused_until:
            self._drop("paused")
            return 0
        if self.rate is not None:
            why = self.rate.holds(self.max_chunk_bytes)
            if why is not None:  # the states are queueing, or enough is in flight: wait
                self.counts.held[why] += 1
                return 0
            if t_s < self._t_next_chunk:  # paced at the rate r
                self.counts.held["paced"] += 1
                return 0
        n = 0
        while self._queue and n < self.chunks_per_state:
            b0, b1 = self._queue[0]
            assert self._scan is not None
            nbytes = send(chunk_of(self._scan, b0, b1, self.description if b0 == 0 else None,
                                   self.description_id, self._stamp))
            if nbytes == 0:
                self.counts.cut_by_send += 1
                self._drop("send_refused")
                self._paused_until = t_s + self.pause_s
                if self.rate is not None:
                    self.rate.lost()
                return n
            self._queue.popleft()
            if self.rate is not None:
                self.rate.chunk_sent(nbytes)
                self._t_next_chunk = t_s + nbytes / self.rate.rate_bytes_per_s
            n += 1
            self.counts.chunks_sent += 1
            self.counts.bytes_sent += nbytes
            if not self._queue:
                self.counts.sent += 1
        return n

    def state_send_failed(self, t_s: float) -> None:
        """The transport refused a state report: scans pause (they go first)."""
        if self._queue:
            self._drop("paused")
        self._paused_until = t_s + self.pause_s
        self.counts.paused += 1
        if self.rate is not None:
            self.rate.lost()

    def echoed(self, now_ns: int, echo_stamp_ns: int, stamp_ns: int,
               echo_hold_ns: int) -> None:
        """A reference that echoes one of this session's states (``ec``, ``ts``, ``eh``
        of its header, ``now_ns`` its arrival, the link's clock): one delay sample for
        the congestion response (slave.scan_congestion (1))."""
        raw = one_way_raw_ns(echo_stamp_ns, stamp_ns, echo_hold_ns)
        if self.rate is not None and raw is not None:
            self.rate.observe(now_ns, echo_stamp_ns, raw, now_ns - echo_stamp_ns - echo_hold_ns)

    def state_sent(self, stamp_ns: int) -> None:
        """A state report left with this stamp (the link's clock): the chunks after it
        are in flight until the master echoes a later one."""
        if self.rate is not None:
            self.rate.state_sent(stamp_ns)

    def _drop(self, why: str) -> None:
        self.counts.chunks_dropped[why] += len(self._queue)
        self._queue.clear()

    def _fill(self, t_s: float) -> None:
        if self._t_fill is not None and self._capacity is not None:
            self._tokens = min(self._capacity, self._tokens
                               + (t_s - self._t_fill) * self.budget_bytes_per_s)
        self._t_fill = t_s

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts and the budget."""
        c = self.counts
        return {"budget_bytes_per_s": self.budget_bytes_per_s,
                "description_id": f"{self.description_id:08x}", "scans_offered": c.offered,
                "scans_sent": c.sent, "scans_over_budget": c.over_budget,
                "scans_cut_by_send": c.cut_by_send,
                "scans_skipped_paused": c.skipped_paused,
                "scans_skipped_busy": c.skipped_busy, "pauses": c.paused,
                "chunks_sent": c.chunks_sent, "chunk_waits": dict(c.held),
                "chunks_dropped": dict(c.chunks_dropped), "bytes_sent": c.bytes_sent,
                "congestion": None if self.rate is None else self.rate.summary()}
