"""The occupancy map in the flight log: ``/map/delta`` messages, and the map rebuilt from them.

The log keeps the map's *states* (unknown / free / occupied per voxel), not the scans:
a ``lidar16`` scan is 2880 beams, 10 a second (~230 kB of JSON each), while the map
changes in a few hundred voxels a second once the room is seen. Two kinds of message
(JSON, the arrays as base64 of zlib-compressed little-endian bytes):

* ``"key"`` (when recording starts, then every :data:`KEYFRAME_S`): the grid (its corner
  in R, voxel side, shape, the room's floor and ceiling heights) and every voxel's
  state (uint8);
* ``"delta"`` (at the map's draw rate, when something changed): the linear indices
  (int32) of the voxels that became occupied, and of those that became free, since the
  previous message.

:class:`MapTrack` rebuilds the states at any time t: the newest keyframe at or before t
and the deltas after it, up to t (forward steps apply only the new deltas). It also
keeps, per voxel, the time of the message in which it became occupied: the replay's age
colour counts from there (the live page counts from the voxel's last return).
"""

from __future__ import annotations

import base64
import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

from master.ui.map_view import MapGeometry

KEYFRAME_S = 10.0
"""Seconds between two keyframes of ``/map/delta``."""


def pack(a: NDArray[Any]) -> str:
    """An array's bytes, zlib-compressed, as base64 text."""
    return base64.b64encode(zlib.compress(np.ascontiguousarray(a).tobytes(), 6)).decode()


def unpack(s: str, dtype: type[np.generic]) -> NDArray[Any]:
    return np.frombuffer(zlib.decompress(base64.b64decode(s)), dtype=dtype)


def keyframe_message(t_s: float, g: MapGeometry, states: NDArray[np.uint8]) -> dict[str, Any]:
    return {"t_s": t_s, "kind": "key", "lo_r": list(g.lo_r), "resolution_m": g.resolution_m,
            "shape": list(g.shape), "floor_z_m": g.floor_z_m, "ceiling_z_m": g.ceiling_z_m,
            "states": pack(states.astype(np.uint8).reshape(-1))}


def delta_message(t_s: float, occupied: NDArray[np.integer],
                  free: NDArray[np.integer]) -> dict[str, Any]:
    return {"t_s": t_s, "kind": "delta", "occupied": pack(occupied.astype("<i4")),
            "free": pack(free.astype("<i4"))}


def geometry_of(msg: dict[str, Any]) -> MapGeometry:
    lo = msg["lo_r"]
    sh = msg["shape"]
    return MapGeometry((float(lo[0]), float(lo[1]), float(lo[2])), float(msg["resolution_m"]),
                       (int(sh[0]), int(sh[1]), int(sh[2])), float(msg["floor_z_m"]),
                       float(msg["ceiling_z_m"]))


class MapRecording:
    """What the master writes to ``/map/delta``: a keyframe first and every
    :data:`KEYFRAME_S`, then the changes (:meth:`message`)."""

    def __init__(self, g: MapGeometry) -> None:
        self.geometry = g
        self._recorded: NDArray[np.uint8] | None = None
        self._next_key_s = -np.inf

    def restart(self) -> None:
        """The next message is a keyframe (a new recording)."""
        self._recorded = None

    def key_due(self, t_s: float) -> bool:
        """The next message is a keyframe."""
        return self._recorded is None or t_s >= self._next_key_s

    def message(self, t_s: float, states: NDArray[np.uint8]) -> dict[str, Any] | None:
        """The message that brings the log to ``states`` (None: nothing changed)."""
        flat = states.reshape(-1)
        if self._recorded is None or self.key_due(t_s):
            self._recorded = flat.copy()
            self._next_key_s = t_s + KEYFRAME_S
            return keyframe_message(t_s, self.geometry, flat)
        changed = np.flatnonzero(flat != self._recorded)
        if not len(changed):
            return None
        now = flat[changed]
        self._recorded[changed] = now
        return delta_message(t_s, changed[now == 2], changed[now == 1])


class MapTrack:
    """The map of a flight log at any time (module docstring)."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        self.rows = sorted((r for r in rows if r.get("t_s") is not None),
                           key=lambda r: float(r["t_s"]))
        self.t = np.array([float(r["t_s"]) for r in self.rows])
        self.keys = [i for i, r in enumerate(self.rows) if r.get("kind") == "key"]
        self.geometry = geometry_of(self.rows[self.keys[0]]) if self.keys else None
        self._at = -1  # index of the last message applied
        self._states: NDArray[np.uint8] | None = None
        self._t_occ: NDArray[np.float32] | None = None

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def version(self) -> int:
        """The index of the last message applied (changes when the map may have)."""
        return self._at

    def states_at(self, t_s: float) -> tuple[NDArray[np.uint8], NDArray[np.float32]] | None:
        """(states, time each voxel became occupied) at ``t_s``, shaped as the grid;
        None before the first keyframe."""
        g = self.geometry
        upto = int(np.searchsorted(self.t, t_s, side="right")) - 1
        k = max((i for i in self.keys if i <= upto), default=-1)
        if g is None or k < 0:
            return None
        if self._states is None or upto < self._at or k > self._at:
            self._apply_key(k)
        assert self._states is not None and self._t_occ is not None
        for i in range(self._at + 1, upto + 1):
            self._apply(i)
        self._at = upto
        return self._states.reshape(g.shape), self._t_occ.reshape(g.shape)

    def _apply_key(self, k: int) -> None:
        r = self.rows[k]
        self._states = unpack(r["states"], np.uint8).copy()
        self._t_occ = np.where(self._states == 2, float(r["t_s"]), np.nan).astype(np.float32)
        self._at = k

    def _apply(self, i: int) -> None:
        r = self.rows[i]
        assert self._states is not None and self._t_occ is not None
        if r.get("kind") == "key":
            self._apply_key(i)
            return
        occ = unpack(r["occupied"], np.dtype("<i4").type).astype(np.int64)
        free = unpack(r["free"], np.dtype("<i4").type).astype(np.int64)
        self._states[occ] = 2
        self._t_occ[occ] = float(r["t_s"])
        self._states[free] = 1
        self._t_occ[free] = np.nan
