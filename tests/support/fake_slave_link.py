"""A fake link for :class:`slave.site.SlaveSite` in-process: queued references in, reports out.

The in-process slave tests (``tests/slave/test_site.py``, ``tests/slave/test_own_box.py``)
tick the site in simulated time, one control period (:data:`PERIOD_NS`, 500 Hz) at a time.
"""

from __future__ import annotations

from typing import Any

from common.link import LinkStats, Received, Reference, StateReport, encode
from common.link.protocol import Header, Message, ScanChunk

PERIOD_NS = 2_000_000


class FakeLink:
    """Just enough of LinkEndpoint: queued references in, reports out."""

    key: bytes | None = None
    sender_id = "slave"

    def __init__(self) -> None:
        self.stats = LinkStats()
        self.inbox: list[Received] = []
        self.sent: list[StateReport] = []
        self.scans: list[ScanChunk] = []
        self.seq = 0
        self.clock_ns = 0

    def deliver(self, ref: Reference, now_ns: int, *, session: int = 7) -> None:
        self.seq += 1
        h = Header("master", session, self.seq, now_ns - 1_000_000)  # 1 ms on the wire
        self.inbox.append(Received(Message(h, ref), now_ns, True))
        self.stats.accepted += 1

    def poll(self, max_items: int = 256) -> list[Received]:
        out, self.inbox = self.inbox[:max_items], self.inbox[max_items:]
        return out

    def send(self, payload: StateReport) -> None:
        self.sent.append(payload)

    def now_ns(self) -> int:
        return self.clock_ns

    def send_scan(self, chunk: ScanChunk) -> int:
        """Keeps the chunk; its bytes as the real link would send them (no key)."""
        self.scans.append(chunk)
        return len(encode(Message(Header("slave", 1, len(self.scans), self.clock_ns), chunk)))

    def snapshot(self) -> dict[str, Any]:
        return {"accepted": self.stats.accepted, "rejected": 0, "rejected_by_reason": {},
                "sent": len(self.sent), "received": self.stats.accepted, "lost": 0,
                "sessions": 1, "rtt_ms_p50": None, "one_way_ms_p50": 1.0,
                "authenticated": False}
