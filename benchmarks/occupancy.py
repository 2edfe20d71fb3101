"""Map update cost per scan on the master: the project's voxel grid against OctoMap.

``python -m benchmarks.occupancy [--scans 40] [--out build/occupancy_bench.json]`` flies
a range sensor through ``configs/worlds/warehouse.toml`` (the slave's 500 Hz sampling:
each beam at the pose of its own tick, so one ``lidar16`` scan has ~50 origins) and
inserts the same scans into each candidate that imports here:

* ``grid-numba``: :class:`common.world.occupancy.OccupancyMap` (what the master runs);
* ``pyoctomap`` and ``octomap-python``: OctoMap's ``OcTree`` (C++, Hornung et al. 2013)
  through its two PyPI bindings, with the same resolution, probabilities and clamping.
  OctoMap integrates a point cloud from *one* origin, so each scan is inserted as one
  ``insertPointCloud`` per distinct beam origin (returns with ``maxrange`` =
  ``max_range_m``; beams without a return as points beyond ``no_return_carve_m`` with
  that as ``maxrange``, which carves free space and marks no end), ``lazy_eval`` and one
  ``updateInnerOccupancy`` per scan.

Reported per preset and candidate: the median and p90 insert time per scan (ms), and the
occupied voxels at the end. Then the flight log's cost: a minute of scans of each preset
recorded as the master records the map (``/map/delta``, :mod:`master.record.map_log`,
at ``[map] draw_hz``) and, for comparison, as the scans themselves (every beam's time,
origin, direction and range as JSON, as received), each in an MCAP file of its own
(zstd, as :class:`master.record.recorder.FlightRecorder` writes): bytes per minute.
Run it alone (``flock /tmp/quadtele-flight.lock``): the
numbers of docs/world.md were measured so.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from common.config.paths import config_dir
from common.models.state import make_state
from common.world.occupancy import OccupancyConfig, OccupancyMap
from common.world.sensor import PRESETS, RangeSensor, Scan
from common.world.world import World

ROOM_LO, ROOM_HI = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0])
Inserter = Callable[[Scan], int]
"""Insert one scan; returns the occupied voxels so far."""


def flown_scans(preset: str, n: int, seed: int = 1) -> list[Scan]:
    """``n`` scans of ``preset`` sampled at 500 Hz along a slow loop through the warehouse."""
    world = World.load(config_dir() / "worlds" / "warehouse.toml", ROOM_LO, ROOM_HI)
    sensor = RangeSensor(PRESETS[preset], world, seed=seed)
    out: list[Scan] = []
    t, dt = 0.0, 0.002
    while len(out) < n:
        a = 0.25 * t
        pos = (1.2 * np.cos(a) - 1.2, 1.0 * np.sin(a) - 1.5, 1.2 + 0.2 * np.sin(0.7 * t))
        yaw = a + np.pi / 2
        x = make_state(pos, attitude=(np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)))
        scan = sensor.advance(t, x)
        if scan is not None:
            out.append(scan)
        t += dt
    return out


def grid_inserter(cfg: OccupancyConfig) -> Inserter:
    m = OccupancyMap.for_box(ROOM_LO, ROOM_HI, cfg)

    def insert(scan: Scan) -> int:
        m.insert(scan)
        return m.counts()["occupied"]

    return insert


def octomap_inserter(module: str, cfg: OccupancyConfig) -> Inserter:
    """OctoMap through ``module`` (``pyoctomap`` or ``octomap``: the same C++ library)."""
    lib = importlib.import_module(module)
    tree = lib.OcTree(cfg.resolution_m)
    tree.setProbHit(cfg.prob_hit)
    tree.setProbMiss(cfg.prob_miss)
    tree.setClampingThresMin(cfg.clamp_min)
    tree.setClampingThresMax(cfg.clamp_max)
    tree.setOccupancyThres(cfg.occupied_above)
    pyocto = module == "pyoctomap"

    def cloud(points: np.ndarray, origin: np.ndarray, maxrange: float) -> None:
        p = np.ascontiguousarray(points, float)
        if pyocto:
            tree.insertPointCloud(p, np.ascontiguousarray(origin, float), maxrange, True)
        else:
            tree.insertPointCloud(p, np.ascontiguousarray(origin, float), maxrange=maxrange,
                                  lazy_eval=True)

    def insert(scan: Scan) -> int:
        r = scan.ranges_m
        origins, group = np.unique(scan.origins_r, axis=0, return_inverse=True)
        for g, o in enumerate(origins):
            sel = group.reshape(-1) == g
            ret = sel & np.isfinite(r)
            if ret.any():
                cloud(scan.origins_r[ret] + scan.directions_r[ret] * r[ret, None], o,
                      cfg.max_range_m)
            nor = sel & np.isinf(r)
            if nor.any() and cfg.no_return == "carve":
                cloud(scan.origins_r[nor] + scan.directions_r[nor] * 2 * cfg.no_return_carve_m,
                      o, cfg.no_return_carve_m)
        tree.updateInnerOccupancy()
        return sum(1 for leaf in tree.begin_leafs() if tree.isNodeOccupied(leaf)) \
            if insert.final else 0  # type: ignore[attr-defined]

    insert.final = False  # type: ignore[attr-defined]
    return insert


def measure(name: str, make: Callable[[], Inserter], scans: list[Scan]) -> dict[str, Any]:
    try:
        insert = make()
    except ImportError as exc:
        return {"candidate": name, "available": False, "why": str(exc)}
    insert(scans[0])  # warm-up (numba compiles or loads its cache)
    times = []
    for s in scans[1:-1]:
        t0 = time.perf_counter()
        insert(s)
        times.append(time.perf_counter() - t0)
    if hasattr(insert, "final"):
        insert.final = True  # count the leaves once, outside the timing
    occupied = insert(scans[-1])
    ms = np.asarray(times) * 1e3
    return {"candidate": name, "available": True, "scans": len(times),
            "insert_ms_p50": round(float(np.median(ms)), 3),
            "insert_ms_p90": round(float(np.percentile(ms, 90)), 3),
            "occupied_voxels": occupied}


def record_bytes_per_minute(preset: str, tmp: Path) -> dict[str, Any]:
    """One minute of ``preset`` scans logged as map deltas and as raw scans (MCAP bytes)."""
    from common.config import ConfigFile
    from common.config.paths import DEFAULT_CONFIG
    from common.control.workspace import Workspace
    from master.map import MapConfig, MapOwner
    from master.record.recorder import FlightRecorder

    cf = ConfigFile.load(DEFAULT_CONFIG)
    cfg = MapConfig.from_file(cf)
    scans = flown_scans(preset, round(60.0 * PRESETS[preset].rate_hz))
    pending: list[Scan] = []
    owner = MapOwner(cfg, Workspace.from_section(cf.section("workspace")),
                     lambda: [pending.pop(0)] if pending else [])
    deltas = FlightRecorder(tmp / f"{preset}-map.mcap")
    raw = FlightRecorder(tmp / f"{preset}-scans.mcap")
    raw.add_channel("/scans", like="/events")
    messages = 0
    for s in scans:
        t = float(s.t_s.max())
        pending.append(s)
        owner.tick(t)
        msg = owner.record(t)
        if msg is not None:
            deltas.write("/map/delta", t, msg)
            messages += 1
        raw.write("/scans", t, {"t_s": t, "t": np.round(s.t_s, 4).tolist(),
                                "origins": np.round(s.origins_r, 4).tolist(),
                                "directions": np.round(s.directions_r, 5).tolist(),
                                "ranges": np.round(s.ranges_m, 4).tolist()})
    deltas.close()
    raw.close()
    span_min = (float(scans[-1].t_s.max()) - float(scans[0].t_s.min())) / 60.0
    return {"preset": preset, "scans": len(scans), "map_messages": messages,
            "map_delta_kB_per_min": round(deltas.path.stat().st_size / 1e3 / span_min, 1),
            "raw_scans_kB_per_min": round(raw.path.stat().st_size / 1e3 / span_min, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.occupancy", description=__doc__)
    ap.add_argument("--scans", type=int, default=40)
    ap.add_argument("--out", default="build/occupancy_bench.json")
    args = ap.parse_args(argv)
    cfg = OccupancyConfig()
    rows: list[dict[str, Any]] = []
    for preset in ("lidar16", "scan2d"):
        scans = flown_scans(preset, args.scans)
        n_origins = float(np.median([len(np.unique(s.origins_r, axis=0)) for s in scans]))
        for name, make in (("grid-numba", lambda: grid_inserter(cfg)),
                           ("pyoctomap", lambda: octomap_inserter("pyoctomap", cfg)),
                           ("octomap-python", lambda: octomap_inserter("octomap", cfg))):
            row = {"preset": preset, "beams": len(scans[0].ranges_m),
                   "origins_per_scan": n_origins, **measure(name, make, scans)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    import tempfile

    logs = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("lidar16", "scan2d"):
            logs.append(record_bytes_per_minute(preset, Path(tmp)))
            print(json.dumps(logs[-1]), flush=True)
    load = os.getloadavg()[0]
    out = {"rows": rows, "log": logs, "load_avg_1min": round(load, 2), "cpus": os.cpu_count(),
           "python": sys.version.split()[0]}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"load average {load:.2f}; written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
