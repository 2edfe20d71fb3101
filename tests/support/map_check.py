"""The master's occupancy map as its flight log has it, against the world the slave flew in.

The master never knows the world; a test does: :func:`logged_map_precision` rebuilds the
map at the end of a flight from the log's ``/map/delta`` messages
(:class:`master.record.map_log.MapTrack`) and measures the share of its occupied voxels
that lie on a surface of the world (:func:`common.world.map_truth.surface_distance`
within one voxel); the rest are occupied in the map and free in the truth.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from common.config import ConfigFile
from common.config.paths import config_dir
from common.control.workspace import Workspace
from common.world.map_truth import surface_distance
from common.world.occupancy import OCCUPIED
from common.world.world import World
from master.map import room_r
from master.record.map_log import MapTrack
from tests.support.processes import CONFIG


def logged_map_precision(record: dict[str, list[dict[str, Any]]], world_file: str
                         ) -> dict[str, float | int]:
    """``occupied`` voxels at the end of the log, ``on_surface`` of them, ``precision``
    (their share; the issue asks ≥ 98 %), for the world ``configs/<world_file>``."""
    rows = record.get("/map/delta", [])
    track = MapTrack(rows)
    g = track.geometry
    assert g is not None and len(track), "no /map/delta keyframe in the flight log"
    got = track.states_at(float(track.t[-1]))
    assert got is not None
    states, _ = got
    ijk = np.argwhere(states == OCCUPIED)
    centres = np.asarray(g.lo_r) + (ijk + 0.5) * g.resolution_m
    ws = Workspace.from_section(ConfigFile.load(CONFIG).section("workspace"))
    world = World.load(Path(config_dir()) / world_file, *room_r(ws))
    on = int(np.count_nonzero(surface_distance(world, centres) <= g.resolution_m))
    n = len(centres)
    return {"occupied": n, "on_surface": on, "precision": round(on / n, 4) if n else 0.0,
            "messages": len(rows)}
