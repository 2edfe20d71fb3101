"""The master's side of the scans on the wire (v4): chunks in, :class:`Scan` objects out.

:class:`ScanAssembler` is fed the scan chunks the endpoint accepted (their trailer,
schema, bounds, session and their own sequence stream checked: PROTOCOL.md §5, §8)
and rebuilds each scan from them without the sender's configuration:

* a chunk that carries a sensor description (the first of each scan does) stores it
  under its id (the last :data:`MAX_DESCRIPTIONS` ids); the beams of a description are
  built once, by ``SensorSpec.beams()`` (:func:`common.link.scans.spec_of`);
* a chunk whose id names no stored description cannot be placed: refused as
  ``unknown_sensor`` (it happens when the first chunk of the first scans was lost); one
  whose beams lie beyond its description's is ``out_of_bounds``;
* chunks of one scan arrive in the order they were sent (the sequence stream drops the
  late ones): the scan is complete when every beam has come, and handed out *partial*
  (with the beams that came) when a chunk of another scan arrives first, or when
  nothing more came for :data:`PARTIAL_AFTER_S`;
* the scans handed out wait in a bounded queue (:data:`MAX_SCANS`) until
  :meth:`ScanAssembler.drain`; when it is full the oldest is dropped and counted.

Each beam's time, origin and direction come from its chunk's two poses
(:func:`common.link.scans.beams_of_chunk`); times are on the receiver's clock when the
caller can map the sender's stamps to it.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from common.link.codec import Rejected
from common.link.protocol import ScanChunk, SensorDescription
from common.link.scans import Beams, beams_of_chunk
from common.world.sensor import Scan

#: Scans kept for :meth:`ScanAssembler.drain` (drop-oldest beyond).
MAX_SCANS: Final = 16
#: Sensor descriptions remembered, by id.
MAX_DESCRIPTIONS: Final = 4
#: A scan still missing beams is handed out this long after its last chunk (s).
PARTIAL_AFTER_S: Final = 1.0

_COLUMNS: Final = ("t_s", "origins_r", "directions_r", "beams_body", "ranges_m",
                   "attitudes_r")


@dataclass
class _Pending:
    index: int
    desc_id: int
    beam_count: int
    last_ns: int
    parts: list[dict[str, Any]] = field(default_factory=list)
    got: int = 0


@dataclass
class ScanCounts:
    """What the assembler did: chunks used, scans handed out complete or partial, scans
    dropped from the full queue, beams handed out."""

    chunks: int = 0
    complete: int = 0
    partial: int = 0
    dropped: int = 0
    beams: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"chunks": self.chunks, "scans_complete": self.complete,
                "scans_partial": self.partial, "scans_dropped": self.dropped,
                "beams": self.beams}


class ScanAssembler:
    """Scan chunks in (:meth:`add`), rebuilt scans out (:meth:`drain`); module docstring."""

    def __init__(self, max_scans: int = MAX_SCANS, *,
                 partial_after_s: float = PARTIAL_AFTER_S) -> None:
        self._queue: deque[Scan] = deque(maxlen=max_scans)
        self._descriptions: OrderedDict[int, tuple[SensorDescription, Beams]] = OrderedDict()
        self._pending: _Pending | None = None
        self._partial_after_ns = int(partial_after_s * 1e9)
        self.counts = ScanCounts()

    def add(self, c: ScanChunk, now_ns: int, to_local_s: Callable[[int], float]) -> None:
        """Use one accepted chunk; :class:`Rejected` (``unknown_sensor``,
        ``out_of_bounds``) if it cannot be placed."""
        known = self._descriptions.get(c.description_id)
        if c.description is not None and (known is None or known[0] != c.description):
            known = (c.description, Beams.of(c.description))
            self._descriptions[c.description_id] = known
            while len(self._descriptions) > MAX_DESCRIPTIONS:
                self._descriptions.popitem(last=False)
        if known is None:
            raise Rejected("unknown_sensor", f"scan {c.scan_index} names sensor description "
                           f"{c.description_id:08x}, not received (yet)")
        desc, beams = known
        if c.first_beam + c.beam_count > desc.beam_count:
            raise Rejected("out_of_bounds", f"beams {c.first_beam}+{c.beam_count} beyond the "
                           f"{desc.beam_count} of sensor {desc.name}")
        p = self._pending
        if p is not None and (p.index != c.scan_index or p.desc_id != c.description_id):
            self._hand_out(p)
            p = None
        if p is None:
            p = self._pending = _Pending(c.scan_index, c.description_id, desc.beam_count, now_ns)
        p.parts.append(beams_of_chunk(c, beams, to_local_s))
        p.got += c.beam_count
        p.last_ns = now_ns
        self.counts.chunks += 1
        if p.got >= p.beam_count:
            self._hand_out(p)

    def drain(self, now_ns: int) -> list[Scan]:
        """The scans rebuilt since the last call, oldest first (a scan missing beams for
        longer than ``partial_after_s`` is handed out as it is)."""
        p = self._pending
        if p is not None and now_ns - p.last_ns > self._partial_after_ns:
            self._hand_out(p)
        out = list(self._queue)
        self._queue.clear()
        return out

    def _hand_out(self, p: _Pending) -> None:
        self._pending = None
        # in sequence order, which is the sender's beam order
        cols = {k: np.concatenate([d[k] for d in p.parts]) for k in _COLUMNS}
        scan = Scan(p.index, cols["t_s"], cols["origins_r"], cols["directions_r"],
                    cols["beams_body"], cols["ranges_m"], 0.0, cols["attitudes_r"])
        if p.got >= p.beam_count:
            self.counts.complete += 1
        else:
            self.counts.partial += 1
        self.counts.beams += len(scan.ranges_m)
        if len(self._queue) == self._queue.maxlen:
            self.counts.dropped += 1
        self._queue.append(scan)
