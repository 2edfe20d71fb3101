"""Scans on the wire (v4), as pure functions: quantise, describe, chunk, rebuild.

A completed :class:`common.world.sensor.Scan` goes down the link as
:class:`~common.link.protocol.ScanChunk` datagrams (PROTOCOL.md §3, "Scan payload"):

* **ranges** as big-endian uint16 codes, c = round(r / Δ) with Δ = 1 mm
  (:data:`~common.link.protocol.RANGE_STEP_M`), 0 for an invalid beam (NaN: below the
  minimum range, or a dropout), 65535 for no return (inf); decoded r̂ = c Δ, so
  |r̂ − r| ≤ Δ / 2 = 0.5 mm for every range the sensor can give (up to 65.534 m), far
  below the presets' noise σ (1–3 cm);
* **chunks** of consecutive beams (in the sensor's order: by phase), each filling a
  datagram of at most ``max_datagram_bytes`` (960 by default, well under a 1200-byte
  path MTU and the link's 1024), the first one of each scan carrying the sensor's
  description, so that a receiver rebuilds the beams without the sender's config;
* **poses**: each chunk carries the position and attitude of its first and last beam and
  their sample stamps. The receiver gives beam i of a chunk the fraction
  f_i = (φ_i − φ_a) / (φ_b − φ_a) of the chunk's span by its phase φ (0 when the span
  has one phase), its time t_a + f_i (t_b − t_a), its origin ξ_a + f_i (ξ_b − ξ_a) and its
  attitude the normalised lerp of q_a and q_b (the shorter way round), and its direction
  d_i = L_q(b_i) (2.46). A chunk of the lidar16 preset spans 1/8 of its 100 ms period:
  over 12.5 ms the path's departure from the chord is below a t² / 8 = 0.2 mm at
  a = 10 m/s², and the beam times are the 2 ms ticks they were cast at, to a tick.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable
from typing import Any, Final

import msgpack
import numpy as np

from common.link.codec import _description_wire, packed_payload_bytes
from common.link.protocol import (
    MAX_SCAN_BEAMS,
    MAX_SCAN_RANGE_M,
    RANGE_CODE_INVALID,
    RANGE_CODE_NO_RETURN,
    RANGE_STEP_M,
    ScanChunk,
    SensorDescription,
)
from common.maths.quaternion import Array
from common.world.sensor import Scan, SensorSpec

#: The largest scan datagram the chunker makes, trailer included.
SCAN_DATAGRAM_BYTES: Final = 960
_BIN16_HEADER: Final = 3  # msgpack bin 16: 0xc5 + 2-byte length


def quantise_ranges(ranges_m: Array) -> bytes:
    """The wire codes of ``ranges_m`` (module docstring): 2 bytes per beam, big-endian."""
    r = np.asarray(ranges_m, float)
    steps = np.rint(np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0) / RANGE_STEP_M)
    codes = np.clip(steps, 1, RANGE_CODE_NO_RETURN - 1)
    codes = np.where(np.isposinf(r), RANGE_CODE_NO_RETURN, codes)
    codes = np.where(np.isnan(r) | np.isneginf(r), RANGE_CODE_INVALID, codes)
    return codes.astype(">u2").tobytes()


def dequantise_ranges(codes: bytes) -> Array:
    """Ranges (m) of wire codes: NaN for invalid, inf for no return."""
    c = np.frombuffer(codes, ">u2").astype(float)
    r = c * RANGE_STEP_M
    r[c == RANGE_CODE_INVALID] = np.nan
    r[c == RANGE_CODE_NO_RETURN] = np.inf
    return r


def description_of(spec: SensorSpec) -> SensorDescription:
    """The wire description of a sensor (every field of its spec)."""
    if spec.range_max_m > MAX_SCAN_RANGE_M:
        raise ValueError(f"sensor {spec.name}: range_max_m {spec.range_max_m:g} m is beyond "
                         f"what a scan on the wire carries ({MAX_SCAN_RANGE_M:g} m)")
    return SensorDescription(**{f.name: getattr(spec, f.name)
                                for f in dataclasses.fields(SensorSpec)})


def spec_of(d: SensorDescription) -> SensorSpec:
    """The sensor spec a description stands for (``beams()`` rebuilds its beams)."""
    return SensorSpec(**{f.name: getattr(d, f.name) for f in dataclasses.fields(SensorSpec)})


def description_id(d: SensorDescription) -> int:
    """The id the reference slave gives a description: the CRC-32 of its wire map packed
    with sorted keys, so it changes whenever the description does."""
    wire = _description_wire(d)
    return zlib.crc32(msgpack.packb({k: wire[k] for k in sorted(wire)}, use_bin_type=True))


@dataclasses.dataclass(frozen=True)
class ChunkLayout:
    """How a sensor's scans are cut: ``first`` beams in the first chunk (it carries the
    description), ``later`` in each other, so that every chunk's payload map packs to at
    most ``payload_room`` bytes whatever its index, stamps and beams (each bound is taken
    at the widest integers); ``first_bytes`` and ``later_bytes`` bound a chunk's payload
    besides its ranges."""

    beam_count: int
    first: int
    later: int
    first_bytes: int
    later_bytes: int

    def spans(self) -> list[tuple[int, int]]:
        """(first beam, end) of each chunk of a scan."""
        out, b0 = [], 0
        while b0 < self.beam_count:
            b1 = min(self.beam_count, b0 + (self.first if b0 == 0 else self.later))
            out.append((b0, b1))
            b0 = b1
        return out

    def payload_bytes(self) -> int:
        """An upper bound of a whole scan's payload bytes (ranges included)."""
        return sum((self.first_bytes if b0 == 0 else self.later_bytes) + 2 * (b1 - b0)
                   for b0, b1 in self.spans())


def chunk_layout(desc: SensorDescription, desc_id: int, payload_room: int) -> ChunkLayout:
    """The :class:`ChunkLayout` of ``desc`` for chunks of at most ``payload_room`` bytes."""
    wide, unit, far = 2**64 - 1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)

    def overhead(d: SensorDescription | None) -> int:  # the payload without its ranges
        c = ScanChunk(wide, MAX_SCAN_BEAMS, b"\x00\x00", wide, wide, far, unit, far, unit,
                      desc_id, d)
        return packed_payload_bytes(c) - 2 - 2 + _BIN16_HEADER  # bin 8 of 2 → bin 16

    first, later = overhead(desc), overhead(None)
    n_first, n_later = ((payload_room - o) // 2 for o in (first, later))
    if n_first < 1 or n_later < 1:
        raise ValueError(f"a scan datagram of {payload_room} payload bytes cannot carry a "
                         f"beam of sensor {desc.name} (its description takes {first})")
    return ChunkLayout(desc.beam_count, n_first, n_later, first, later)


def chunk_of(scan: Scan, b0: int, b1: int, desc: SensorDescription | None, desc_id: int,
             stamp_ns: Callable[[float], int]) -> ScanChunk:
    """Beams ``b0`` … ``b1`` − 1 of ``scan`` as one chunk; ``stamp_ns`` maps a sample time
    (the sensor's clock, s) to the sender's link clock (ns); the scan needs its per-beam
    attitudes."""
    if scan.attitudes_r is None:
        raise ValueError("a scan chunk needs the scan's per-beam attitudes (Scan.attitudes_r)")
    o, q, t = scan.origins_r, scan.attitudes_r, scan.t_s
    qa, qb = (q[i] / np.linalg.norm(q[i]) for i in (b0, b1 - 1))
    return ScanChunk(scan.index, b0, quantise_ranges(scan.ranges_m[b0:b1]),
                     max(0, stamp_ns(float(t[b0]))), max(0, stamp_ns(float(t[b1 - 1]))),
                     tuple(o[b0]), tuple(qa), tuple(o[b1 - 1]), tuple(qb), desc_id, desc)


def chunk_scan(scan: Scan, desc: SensorDescription, desc_id: int, *,
               stamp_ns: Callable[[float], int], payload_room: int) -> list[ScanChunk]:
    """``scan`` as the chunks of :func:`chunk_layout` (the first carries ``desc``)."""
    layout = chunk_layout(desc, desc_id, payload_room)
    if len(scan.ranges_m) != layout.beam_count:
        raise ValueError(f"scan has {len(scan.ranges_m)} beams, its sensor "
                         f"{layout.beam_count}")
    return [chunk_of(scan, b0, b1, desc if b0 == 0 else None, desc_id, stamp_ns)
            for b0, b1 in layout.spans()]


@dataclasses.dataclass(frozen=True)
class Beams:
    """A description's beams, rebuilt once: body-frame unit vectors (n, 3), phases (n,)."""

    body: Array
    phases: Array

    @classmethod
    def of(cls, d: SensorDescription) -> Beams:
        body, _limits, phases = spec_of(d).beams()
        return cls(body, phases)


def rotate(q: Array, v: Array) -> Array:
    """L_q(v) (2.46) row by row: unit quaternions q (n, 4), scalar first, vectors v (n, 3)."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return np.asarray(v + w * t + np.cross(u, t))


def beams_of_chunk(c: ScanChunk, beams: Beams, to_local_s: Callable[[int], float]
                   ) -> dict[str, Any]:
    """The chunk's beams as Scan columns (``t_s``, ``origins_r``, ``directions_r``,
    ``beams_body``, ``ranges_m``, ``attitudes_r``), each pose interpolated (module docstring);
    ``to_local_s`` maps a sender stamp (ns) to the receiver's time (s)."""
    i = np.arange(c.first_beam, c.first_beam + c.beam_count)
    ph = beams.phases[i]
    span = ph[-1] - ph[0]
    f = (ph - ph[0]) / span if span > 0 else np.zeros(len(i))
    f1 = f[:, None]
    qa, qb = np.asarray(c.q_first), np.asarray(c.q_last)
    if float(qa @ qb) < 0.0:
        qb = -qb
    q = (1.0 - f1) * qa + f1 * qb
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    xa, xb = np.asarray(c.x_first), np.asarray(c.x_last)
    ta, tb = to_local_s(c.t_first_ns), to_local_s(c.t_last_ns)
    body = beams.body[i]
    return {"t_s": ta + f * (tb - ta), "origins_r": (1.0 - f1) * xa + f1 * xb,
            "directions_r": rotate(q, body), "beams_body": body,
            "ranges_m": dequantise_ranges(c.codes), "attitudes_r": q}
