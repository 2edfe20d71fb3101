"""The master's occupancy map: the scans that come back from the slave, integrated and drawn.

:class:`MapOwner` is the one owner of the map (:class:`common.world.occupancy.
OccupancyMap`, a grid over the ``[workspace]`` room in R with a voxel of margin). Each
tick of the master it takes what a :data:`ScanSource` has (``link.drain_scans``: the
scans received since the last call, each beam with its own time, origin and direction,
so the delay does not smear the map) and inserts them; with nothing received the tick
costs one call and a length check, and it inserts one scan at most (the oldest waiting),
so the 100 Hz loop never pays for a burst. It keeps the counts (scans, beams, voxels free and
occupied, the insert time per scan) and produces:

* the page's draws (:meth:`MapOwner.draw`): at most ``[map] draw_hz`` a second, and only
  the tiles that changed (:mod:`master.ui.map_view`), so the page stays responsive;
* the flight log's ``/map/delta`` messages (:meth:`MapOwner.record`,
  :mod:`master.record.map_log`), at the same rate.

``[map]`` (:class:`MapConfig`) holds the sensor model (OctoMap's defaults), the ranges,
what a beam without a return carves, the drawing rate and the colouring.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from common.config import ConfigFile, Section, nested, param, read_config
from common.control.workspace import Workspace
from common.maths.frames import vector_v_to_r
from common.maths.quaternion import Array
from common.rounding import rounded
from common.stats import RollingWindow
from common.world.occupancy import OccupancyConfig, OccupancyMap
from common.world.sensor import Scan
from master.record.map_log import MapRecording
from master.ui.map_view import (
    COLOR_MODES,
    TILE_VOXELS,
    MapDraw,
    MapGeometry,
    age_step,
    band_layers,
    drawn_layers,
    tile_cloud,
    top_raster,
)

if TYPE_CHECKING:
    from master.link import MasterLink

log = logging.getLogger(__name__)

ScanSource = Callable[[], list[Scan]]
"""The scans received since the last call (the link's ``drain_scans``)."""
INSERT_TIMES_KEPT = 10_000
BACKLOG_SCANS = 50
"""Scans waiting for their insert at most (5 s of a 10 Hz sensor); older ones are dropped."""


@dataclass(frozen=True)
class MapConfig:
    """``[map]``: the master's occupancy map (docs/world.md, "The map on the master")."""

    occupancy: OccupancyConfig = nested(OccupancyConfig)
    draw_hz: float = param(2.0, gt=0.0, le=30.0, unit="Hz",
                           doc="page updates of the map per second (only what changed)")
    color_by: str = param("height", choices=COLOR_MODES, doc='"height" or "age"')
    age_full_s: float = param(30.0, gt=0.0, doc="age colour: fresh to old over this")
    draw_floor_and_ceiling: bool = param(False, doc="draw the room's floor and ceiling voxels")
    top_band_m: float = param(0.5, gt=0.0,
                              doc="the top views show the map within this of the drone's height")

    @classmethod
    def from_section(cls, sec: Section) -> MapConfig:
        c = read_config(cls, sec)
        return replace(c, occupancy=OccupancyConfig.from_section(sec))

    @classmethod
    def from_file(cls, cf: ConfigFile) -> MapConfig:
        return cls.from_section(cf.section("map", required=False))


def room_r(workspace: Workspace) -> tuple[Array, Array]:
    """The ``[workspace]`` room (a box in V) as a box (lo, hi) in R."""
    a, b = vector_v_to_r(workspace.room.lo), vector_v_to_r(workspace.room.hi)
    return np.minimum(a, b), np.maximum(a, b)


class MapPainter:
    """What the page must be sent to show the map as it is now: the tiles whose drawn
    voxels (and, by age, their colour steps) changed since the last paint, and the
    top-view raster. Used by the master and by the replay."""

    def __init__(self, geometry: MapGeometry, color_by: str = "height",
                 age_full_s: float = 30.0, floor_and_ceiling: bool = False,
                 top_band_m: float = 0.5) -> None:
        self.geometry = geometry
        self.color_by = color_by
        self.age_full_s = age_full_s
        self.top_band_m = top_band_m
        self.layers = drawn_layers(geometry, floor_and_ceiling)
        self._sig: NDArray[np.int8] = np.full(geometry.shape, -1, np.int8)
        self._raster: NDArray[np.uint8] | None = None

    def forget(self) -> None:
        """The page lost what it had (a replay's seek): the next paint sends everything."""
        self._sig[:] = -2
        self._raster = None

    def band(self, height_m: float | None) -> slice:
        """The z layers the top views show for a drone at ``height_m`` (R z)."""
        return band_layers(self.geometry, self.layers, height_m, self.top_band_m)

    def paint(self, t_s: float, states: NDArray[np.uint8], hit_times: NDArray[np.float32],
              counts: dict[str, int] | None = None,
              height_m: float | None = None) -> MapDraw | None:
        """The update from the last paint to ``states`` (None: nothing to send); the top
        views' raster over the band around ``height_m`` (None: every layer drawn)."""
        occ = states == 2
        sig = np.full(states.shape, -1, np.int8)
        lay = self.layers
        steps = None
        if self.color_by == "age":
            steps = age_step(t_s - hit_times.astype(float), self.age_full_s)
            sig[:, :, lay] = np.where(occ[:, :, lay], steps[:, :, lay], -1)
        else:
            sig[:, :, lay] = np.where(occ[:, :, lay], 0, -1)
        raster = top_raster(states, self.band(height_m))
        cols = (sig != self._sig).any(axis=2)
        raster_new = self._raster is None or not np.array_equal(raster, self._raster)
        if not cols.any() and not raster_new:
            return None
        keys = {(int(a), int(b)) for a, b in np.unique(np.argwhere(cols) // TILE_VOXELS,
                                                       axis=0)}
        tiles = {k: tile_cloud(k, occ, self.geometry, lay, self.color_by, steps)
                 for k in sorted(keys)}
        self._sig = sig
        self._raster = raster
        return MapDraw(t_s, self.geometry, tiles, raster, dict(counts or {}))


class MapOwner:
    """The master's map: scans in from a :data:`ScanSource`, draws and log messages out."""

    def __init__(self, cfg: MapConfig, workspace: Workspace, source: ScanSource) -> None:
        self.cfg = cfg
        self.source = source
        lo, hi = room_r(workspace)
        self.map = OccupancyMap.for_box(lo, hi, cfg.occupancy)
        self.geometry = MapGeometry(
            (float(self.map.lo[0]), float(self.map.lo[1]), float(self.map.lo[2])),
            self.map.resolution_m, (int(self.map.shape[0]), int(self.map.shape[1]),
                                    int(self.map.shape[2])), float(lo[2]), float(hi[2]))
        self.painter = MapPainter(self.geometry, cfg.color_by, cfg.age_full_s,
                                  cfg.draw_floor_and_ceiling, cfg.top_band_m)
        self._band: slice | None = None
        self.recording = MapRecording(self.geometry)
        self.scans = 0
        self.beams = 0
        self.draws = 0
        self.insert_s = RollingWindow(INSERT_TIMES_KEPT)
        self.insert_s_max = 0.0
        self.scans_dropped = 0
        self._backlog: deque[Scan] = deque()
        self._period_s = 1.0 / cfg.draw_hz
        self._next_draw_s = -np.inf
        self._next_record_s = -np.inf
        self._new_since_draw = False
        self._new_since_record = False

    def tick(self, t_s: float) -> int:
        """Take the scans the source has and insert the oldest waiting, one a tick (a
        ``lidar16`` scan costs ~3 ms of the master's 10 ms period; scans come at 10 Hz,
        ticks at 100 Hz, so a backlog only builds behind a stall). Beyond
        :data:`BACKLOG_SCANS` waiting the oldest are dropped and counted. Returns the
        scans inserted (0 or 1)."""
        new = self.source()
        if new:
            self._backlog.extend(new)
            over = len(self._backlog) - BACKLOG_SCANS
            for _ in range(max(over, 0)):
                self._backlog.popleft()
                self.scans_dropped += 1
        if not self._backlog:
            return 0
        # ages count on the session's clock, from this insert (the scan's own times are
        # the link's receive clock)
        r = self.map.insert(self._backlog.popleft(), stamp_s=t_s)
        self.scans += 1
        self.beams += r.beams
        self.insert_s.append(r.compute_s)
        self.insert_s_max = max(self.insert_s_max, r.compute_s)
        self._new_since_draw = self._new_since_record = True
        return 1

    @property
    def waiting(self) -> int:
        """Scans received and not inserted yet."""
        return len(self._backlog)

    def draw(self, t_s: float, height_m: float | None = None) -> MapDraw | None:
        """The page's update, at most ``draw_hz`` a second and only when something (a
        voxel, by age a colour step, the top views' band around the drone's height
        ``height_m`` in R) changed; None otherwise."""
        if t_s < self._next_draw_s or self.scans == 0:
            return None
        band = self.painter.band(height_m)
        if not self._new_since_draw and self.cfg.color_by != "age" and band == self._band:
            return None
        self._next_draw_s = _next_time(self._next_draw_s, t_s, self._period_s)
        self._new_since_draw = False
        self._band = band
        out = self.painter.paint(t_s, self.map.state_grid(), self.map.hit_times(),
                                 self.map.counts(), height_m)
        if out is not None:
            self.draws += 1
        return out

    def record(self, t_s: float) -> dict[str, Any] | None:
        """The ``/map/delta`` message due now, at most ``draw_hz`` a second (None: none)."""
        if t_s < self._next_record_s or self.scans == 0:
            return None
        if not self._new_since_record and not self.recording.key_due(t_s):
            return None
        self._next_record_s = _next_time(self._next_record_s, t_s, self._period_s)
        self._new_since_record = False
        return self.recording.message(t_s, self.map.state_grid())

    def restart_recording(self) -> None:
        """A new flight record: its first ``/map/delta`` is a keyframe."""
        self.recording.restart()
        self._next_record_s = -np.inf

    def summary(self) -> dict[str, Any]:
        """Counts and costs, for the master's summary."""
        p = self.insert_s.percentiles([50], of=lambda v: v * 1e3)
        return {"scans": self.scans, "scans_dropped": self.scans_dropped,
                "beams": self.beams, **self.map.counts(),
                "draws": self.draws, "resolution_m": self.map.resolution_m,
                "voxels": self.map.voxels, "memory_mb": rounded(self.map.memory_bytes / 1e6, 2),
                "insert_ms_p50": None if p is None else rounded(p[0], 3),
                "insert_ms_max": rounded(self.insert_s_max * 1e3, 3) if self.scans else None}


def _next_time(due_s: float, now_s: float, period_s: float) -> float:
    """The next due time after one at ``due_s`` was served at ``now_s``: one period on,
    or one period after now when more than a period late."""
    return due_s + period_s if now_s < due_s + period_s else now_s + period_s


def build_map_owner(cf: ConfigFile, link: MasterLink) -> MapOwner:
    """The map of a run with a link: scans from its ``drain_scans`` (wire v4). Without a
    sensor on the slave nothing comes, and the map costs its grid and one call a tick."""
    return MapOwner(MapConfig.from_file(cf), Workspace.from_section(cf.section("workspace")),
                    link.drain_scans)
