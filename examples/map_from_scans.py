"""A range sensor flown through the warehouse, the occupancy map built from its scans and
compared with the world: ``python -m examples.map_from_scans [--preset lidar16] [--serve]``.

The sensor samples at the slave's 500 Hz (each beam at the pose of its own tick) along
a path through both halves of ``configs/worlds/warehouse.toml`` at 1 m/s; the map is the
master's (``[map]`` of configs/default.toml). Printed: the map's counts and insert cost,
and its accuracy against the world (:mod:`common.world.map_truth`): the share of the
occupied voxels on a surface (the rest are free in the truth), and the share of the
surface voxels the beams reached that are occupied, strictly and within one voxel, for
every surface and for the obstacles alone. ``--serve`` shows the map on the operator
page (http://127.0.0.1:8080) until Ctrl-C.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time

import numpy as np

from common.config import ConfigFile
from common.config.paths import DEFAULT_CONFIG, config_dir
from common.control.workspace import Workspace
from common.maths.frames import vector_r_to_v
from common.models.state import make_state
from common.world.map_truth import map_accuracy
from common.world.sensor import PRESETS, RangeSensor, Scan
from common.world.world import World
from master.map import MapConfig, MapOwner, room_r

PATH_R = [(0.0, 0.0), (0.0, -3.0), (0.0, 3.0), (0.0, 0.0), (-2.3, -0.35), (0.0, 0.0),
          (2.4, 0.0), (2.4, 2.8), (2.4, -1.2), (2.4, 0.0), (0.0, 0.0)]
"""Waypoints (x, y) in R at 1.2 m: the start's side, the gap between the shelves, the
doorway (y = 0, x = 1.5) and the far side."""
SPEED_M_S, HEIGHT_M, DT_S = 1.0, 1.2, 0.002


def fly(sensor: RangeSensor) -> list[Scan]:
    """The scans of one flight along PATH_R, the nose along the path."""
    scans, t = [], 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(PATH_R):
        length = math.hypot(x1 - x0, y1 - y0)
        yaw = math.atan2(y1 - y0, x1 - x0)
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        for k in range(max(1, round(length / SPEED_M_S / DT_S))):
            u = k * DT_S * SPEED_M_S / length
            scan = sensor.advance(t, make_state((x0 + u * (x1 - x0), y0 + u * (y1 - y0),
                                                 HEIGHT_M), attitude=q))
            if scan is not None:
                scans.append(scan)
            t += DT_S
    return scans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="lidar16", choices=["lidar16", "scan2d", "multiranger"])
    ap.add_argument("--serve", action="store_true", help="show the map on the page")
    args = ap.parse_args()
    cf = ConfigFile.load(DEFAULT_CONFIG)
    ws = Workspace.from_section(cf.section("workspace"))
    world = World.load(config_dir() / "worlds" / "warehouse.toml", *room_r(ws))
    scans = fly(RangeSensor(PRESETS[args.preset], world, seed=1))
    pending = list(scans)
    owner = MapOwner(MapConfig.from_file(cf), ws, lambda: [pending.pop(0)] if pending else [])
    while owner.tick(0.0):  # one scan a tick, as the master does
        pass
    acc = map_accuracy(owner.map, world, scans)
    obs = map_accuracy(owner.map, world, scans, obstacles_only=True)
    print(json.dumps({"preset": args.preset, "path_m": round(sum(
        math.dist(a, b) for a, b in itertools.pairwise(PATH_R)), 1),
        "map": owner.summary(), "accuracy": acc.as_dict(),
        "obstacles": {k: v for k, v in obs.as_dict().items() if k.startswith(("surface",
                                                                             "coverage"))}},
        indent=1))
    if args.serve:
        serve(owner, ws)


def serve(owner: MapOwner, ws: Workspace) -> None:
    """The operator page with the map (in this process) until Ctrl-C."""
    from master.ui import CommandQueue, OperatorUI, UiConfig, UiSnapshot

    ui = OperatorUI(UiConfig(separate_process=False), ws, CommandQueue())
    print(f"operator page: {ui.start()}  (Ctrl-C to stop)", flush=True)
    update = owner.draw(0.0, HEIGHT_M)  # the top views: the map around the flying height
    if update is not None:
        ui.publish_map(update)
    ui.publish(UiSnapshot(t_s=0.0, virtual_position=vector_r_to_v(
        np.array([0.0, 0.0, HEIGHT_M]))))
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        ui.stop()


if __name__ == "__main__":
    main()
