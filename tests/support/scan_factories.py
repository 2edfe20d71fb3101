"""Scans for the wire tests, made without the ray caster (no numba compile): the beams of a
preset, sampled along a known accelerating, turning path at the 2 ms ticks a 500 Hz
loop casts them at, with ranges drawn at random (some invalid, some without a return)."""

from __future__ import annotations

import functools

import numpy as np

from common.link.protocol import MessageType, ScanChunk
from common.link.scans import (
    SCAN_DATAGRAM_BYTES,
    chunk_scan,
    description_id,
    description_of,
    rotate,
)
from common.world.sensor import PRESETS, Scan, SensorSpec

TICK_S = 0.002
V0 = np.array([1.5, -0.5, 0.2])  # m/s
A = np.array([2.0, 1.0, -0.5])   # m/s²
YAW_RATE = 1.0                   # rad/s


def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and attitude (yaw at YAW_RATE, a 0.1 rad roll) at time t."""
    x = np.array([0.5, 0.2, 1.2]) + V0 * t + 0.5 * A * t * t
    yaw, roll = YAW_RATE * t, 0.1
    qz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    qx = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
    w1, v1, w2, v2 = qz[0], qz[1:], qx[0], qx[1:]
    q = np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])
    return x, q


def moving_scan(spec: SensorSpec, index: int = 3, t0_s: float = 10.0, seed: int = 0) -> Scan:
    """One scan of ``spec`` along :func:`pose`, each beam at the tick of its phase."""
    body, limits, phases = spec.beams()
    t = t0_s + np.floor(phases / spec.rate_hz / TICK_S) * TICK_S
    poses = [pose(float(ti - t0_s)) for ti in t]
    o = np.array([p[0] for p in poses])
    q = np.array([p[1] for p in poses])
    rng = np.random.default_rng(seed)
    r = rng.uniform(spec.range_min_m, limits)
    r[rng.random(len(r)) < 0.05] = np.nan
    r[rng.random(len(r)) < 0.05] = np.inf
    return Scan(index, t, o, rotate(q, body), body, r, 0.0, q)


def chunks_of(scan: Scan, spec: SensorSpec, key: bytes | None = b"k" * 32) -> list[ScanChunk]:
    """``scan`` chunked as the slave does (stamps: the scan's seconds in ns)."""
    from common.link.codec import envelope_bytes

    d = description_of(spec)
    room = SCAN_DATAGRAM_BYTES - envelope_bytes("slave", MessageType.SCAN, key)
    return chunk_scan(scan, d, description_id(d), stamp_ns=lambda t: round(t * 1e9),
                      payload_room=room)


@functools.cache
def _lidar_chunks() -> tuple[ScanChunk, ...]:
    spec = PRESETS["lidar16"]
    return tuple(chunks_of(moving_scan(spec), spec))


def lidar_chunks() -> list[ScanChunk]:
    """The chunks of one moving lidar16 scan (made once: the chunks are immutable)."""
    return list(_lidar_chunks())
