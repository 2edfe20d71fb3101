"""What the page's render thread measures about itself."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RenderStats:
    """What the render thread measured about itself (server side)."""

    frames: int
    """Render ticks since start."""
    rate_hz: float
    """Achieved tick rate over the recent window."""
    mean_tick_ms: float
    """Mean work per tick (scene + cameras + images when due), ms."""
    max_tick_ms: float
    image_frames: int
    """Top-view/plot refreshes since start."""
    mean_image_ms: float
    """Mean cost of one refresh of both top views and the error plot, ms."""
    clients: int
    snapshots_seen: int
    """Distinct snapshots the render thread has drawn."""
    map_updates: int = 0
    """Occupancy map updates drawn (each: the tiles that changed)."""
    map_tiles: int = 0
    """Map tiles (point clouds) in the scene now."""


class RenderMeter:
    """Counters and recent timings of the render thread (written by it alone)."""

    def __init__(self) -> None:
        self._ticks: deque[float] = deque(maxlen=300)
        self._tick_starts: deque[float] = deque(maxlen=300)
        self._image_costs: deque[float] = deque(maxlen=100)
        self.frames = 0
        self.image_frames = 0
        self.snapshots_seen = 0
        self.map_updates = 0
        self.map_tiles = 0

    def tick_started(self, now: float) -> None:
        self._tick_starts.append(now)

    def tick_done(self, cost_s: float) -> None:
        self.frames += 1
        self._ticks.append(cost_s)

    def images_done(self, cost_s: float) -> None:
        self._image_costs.append(cost_s)
        self.image_frames += 1

    def stats(self, clients: int) -> RenderStats:
        starts = list(self._tick_starts)
        rate = ((len(starts) - 1) / (starts[-1] - starts[0])
                if len(starts) > 1 and starts[-1] > starts[0] else 0.0)
        ticks = list(self._ticks) or [0.0]
        imgs = list(self._image_costs) or [0.0]
        return RenderStats(self.frames, rate, 1e3 * float(np.mean(ticks)),
                           1e3 * float(np.max(ticks)), self.image_frames,
                           1e3 * float(np.mean(imgs)), clients, self.snapshots_seen,
                           self.map_updates, self.map_tiles)
