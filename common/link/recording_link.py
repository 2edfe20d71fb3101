"""A link endpoint that also logs what it sends (the slave's truth log).

:class:`RecordingLink` wraps a :class:`~common.link.endpoint.LinkEndpoint`: every payload
it sends goes to ``log.add(stamp_ns, payload)`` with the send stamp of its header (the
sender's link clock, ns); everything else is the endpoint's. The slave keeps the state
reports it sent (:class:`slave.truth.TruthLog`); the master's session adds the
references it sent to the predictor's history itself
(:class:`master.prediction.ReferenceHistory`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

from common.link.protocol import Message, Payload, ScanChunk
from common.link.transport import MAX_POLL

if TYPE_CHECKING:
    from common.link.endpoint import LinkEndpoint, Received
    from common.link.stats import LinkStats

P = TypeVar("P", bound=Payload)
P_contra = TypeVar("P_contra", contravariant=True)


class SentLog(Protocol[P_contra]):
    """Where :class:`RecordingLink` puts what it sent."""

    def add(self, stamp_ns: int, payload: P_contra, /) -> None: ...


class RecordingLink(Generic[P]):
    """``link``, with each payload it sends also handed to ``log`` with its send stamp.

    It has what the slave's site takes from an endpoint (:class:`slave.site.Link`): the
    key, the sender id, the statistics, ``poll``, ``wait``, ``send``, ``now_ns``,
    ``send_scan`` (scans are not logged) and ``snapshot``, each the endpoint's except
    ``send``; nothing else is passed through."""

    def __init__(self, link: LinkEndpoint, log: SentLog[P]) -> None:
        self._link = link
        self.log = log

    @property
    def key(self) -> bytes | None:
        return self._link.key

    @property
    def sender_id(self) -> str:
        return self._link.sender_id

    @property
    def stats(self) -> LinkStats:
        return self._link.stats

    def now_ns(self) -> int:
        return self._link.now_ns()

    def send_scan(self, chunk: ScanChunk) -> int:
        return self._link.send_scan(chunk)

    def poll(self, max_items: int = MAX_POLL) -> list[Received]:
        return self._link.poll(max_items)

    def wait(self, timeout_s: float) -> bool:
        return self._link.wait(timeout_s)

    def send(self, payload: P) -> Message:
        msg: Message = self._link.send(payload)
        self.log.add(msg.header.stamp_ns, payload)
        return msg

    def snapshot(self) -> dict[str, Any]:
        return self._link.snapshot()
