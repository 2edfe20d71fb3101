"""Ray casting for the emulated range sensor: the candidates measured (docs/world.md).

``python -m benchmarks.raycast [--out build/raycast_bench.json]`` casts the beams of each
sensor preset (the 2880 of ``lidar16`` first) from poses across a shipped world and
reports rays per second for every candidate that imports here:

* ``numba-primitives``: the project's kernel on the primitives themselves
  (:func:`common.world.geometry.sense_beams`, what the slave runs);
* ``mujoco``: ``mj_multiRay`` on an MJCF model of the same boxes, cylinders and walls;
* ``open3d``: ``RaycastingScene`` (Embree) on triangle meshes of them;
* ``trimesh-embreex``: trimesh's Embree ray intersector on the same meshes.

The three libraries are not project dependencies: run the benchmark in an environment
that has them (``pip install mujoco open3d-cpu trimesh embreex``); the candidates that do
not import are reported as such. Every candidate's ranges are checked against the
kernel's (p99 and max range difference: the meshes make a cylinder a 64-gon prism).
Medians of repeated runs; run it alone (``flock /tmp/quadtele-flight.lock``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from common.config.paths import config_dir
from common.models.state import make_state
from common.world.geometry import sense_beams, warm_up
from common.world.sensor import PRESETS, RangeSensor
from common.world.world import World

ROOM_LO, ROOM_HI = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0])
CYLINDER_SIDES = 64
Caster = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(origin (3,), unit directions (n, 3)) → ranges (n,)."""


def numba_caster(world: World) -> Caster:
    n_max = 100_000
    out_t, out_o, out_d, out_r = (np.empty(n_max), np.empty((n_max, 3)),
                                  np.empty((n_max, 3)), np.empty(n_max))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    noise, lost = np.zeros(n_max), np.zeros(n_max, np.bool_)
    limits = np.full(n_max, np.inf)

    def cast(o: np.ndarray, d: np.ndarray) -> np.ndarray:
        n = len(d)
        sense_beams(world.packed, world.lo, world.hi, d, limits, 0, n, q, o, 0.0, noise,
                    lost, 0.0, out_t, out_o, out_d, out_r)
        return out_r[:n].copy()

    return cast


def _box_mesh(center: np.ndarray, half: np.ndarray, yaw: float
              ) -> tuple[np.ndarray, np.ndarray]:
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                       float) * half
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = corners @ rot.T + center
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return v, f


def _cylinder_mesh(center: np.ndarray, r: float, hz: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0, 2 * np.pi, CYLINDER_SIDES, endpoint=False)
    ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.full(len(a), -hz)], np.c_[ring, np.full(len(a), hz)],
                        [[0.0, 0.0, -hz], [0.0, 0.0, hz]]]) + center
    n = len(a)
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + i], [j, n + j, n + i], [2 * n, j, i], [2 * n + 1, n + i, n + j]]
    return v, np.array(faces)


def world_mesh(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the obstacles and of the room (a cylinder as a 64-gon prism)."""
    parts = [_box_mesh((world.lo + world.hi) / 2, (world.hi - world.lo) / 2, 0.0)]
    for o in world.obstacles:
        c = np.asarray(o.center)
        parts.append(_box_mesh(c, 0.5 * np.asarray(o.size), math.radians(o.yaw_deg))
                     if o.kind == "box" else _cylinder_mesh(c, o.radius, 0.5 * o.height))
    vs, fs, base = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + base)
        base += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def mujoco_caster(world: World) -> Caster:
    import mujoco

    lo, hi = world.lo, world.hi
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    walls = []
    t = 0.05
    for axis in range(3):
        for side in (-1, 1):
            pos, size = mid.copy(), half.copy()
            pos[axis] = mid[axis] + side * (half[axis] + t)
            size[axis] = t
            walls.append(f'<geom type="box" pos="{_s(pos)}" size="{_s(size)}"/>')
    geoms = []
    for o in world.obstacles:
        if o.kind == "box":
            geoms.append(f'<geom type="box" pos="{_s(o.center)}" '
                         f'size="{_s(0.5 * np.asarray(o.size))}" euler="0 0 {o.yaw_deg}"/>')
        else:
            geoms.append(f'<geom type="cylinder" pos="{_s(o.center)}" '
                         f'size="{o.radius} {0.5 * o.height}"/>')
    xml = (f'<mujoco><compiler angle="degree"/><worldbody>{"".join(walls + geoms)}'
           f'</worldbody></mujoco>')
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)

    def cast(o: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        n = len(dirs)
        geomid = np.zeros(n, np.int32)
        dist = np.zeros(n)
        mujoco.mj_multiRay(m, d, o.astype(float), dirs.ravel().astype(float), None, True,
                           -1, geomid, dist, None, n, 100.0)
        return np.where(geomid < 0, np.inf, dist)

    return cast


def _s(v: Any) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def open3d_caster(world: World) -> Caster:
    import open3d as o3d

    v, f = world_mesh(world)
    scene = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(v.astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(f.astype(np.int32))
    scene.add_triangles(mesh)

    def cast(o: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        rays = np.concatenate([np.broadcast_to(o, dirs.shape), dirs], axis=1).astype(np.float32)
        ans = scene.cast_rays(o3d.core.Tensor(rays))
        return np.asarray(ans["t_hit"].numpy(), float)

    return cast


def trimesh_caster(world: World) -> Caster:
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    v, f = world_mesh(world)
    mesh = trimesh.Trimesh(v, f, process=False)
    rmi = RayMeshIntersector(mesh)

    def cast(o: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        origins = np.ascontiguousarray(np.broadcast_to(o, dirs.shape))
        loc, idx_ray, _ = rmi.intersects_location(origins, dirs, multiple_hits=False)
        out = np.full(len(dirs), np.inf)
        out[idx_ray] = np.linalg.norm(loc - origins[idx_ray], axis=1)
        return out

    return cast


CANDIDATES: dict[str, Callable[[World], Caster]] = {
    "numba-primitives": numba_caster,
    "mujoco": mujoco_caster,
    "open3d": open3d_caster,
    "trimesh-embreex": trimesh_caster,
}


def version_of(name: str) -> str | None:
    mod = {"numba-primitives": "numba", "mujoco": "mujoco", "open3d": "open3d",
           "trimesh-embreex": "embreex"}[name]
    try:
        from importlib.metadata import version

        return version({"open3d": "open3d-cpu"}.get(mod, mod))
    except Exception:
        try:
            return str(__import__(mod).__version__)
        except Exception:
            return None


def measure(world: World, preset: str, repeats: int, poses: np.ndarray) -> dict[str, Any]:
    beams = RangeSensor(PRESETS[preset], world).beams
    ref_cast = numba_caster(world)
    refs = [ref_cast(p, beams) for p in poses]
    out: dict[str, Any] = {}
    for name, make in CANDIDATES.items():
        try:
            cast = make(world)
        except ImportError as exc:
            out[name] = {"available": False, "why": str(exc)}
            continue
        got = [cast(p, beams) for p in poses]  # warm-up and the check
        err = np.concatenate([np.where(np.isfinite(r) | np.isfinite(g), np.abs(g - r), 0.0)
                              for g, r in zip(got, refs, strict=True)])
        per_scan = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for p in poses:
                cast(p, beams)
            per_scan.append((time.perf_counter() - t0) / len(poses))
        med = statistics.median(per_scan)
        out[name] = {"available": True, "version": version_of(name),
                     "range_error_p99_m": float(np.percentile(err, 99)),
                     "range_error_max_m": float(err.max()),
                     "ms_per_scan": round(med * 1e3, 4), "rays_per_s": round(len(beams) / med)}
    return {"rays_per_scan": len(beams), "candidates": out}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.raycast", description=__doc__)
    ap.add_argument("--out", default="build/raycast_bench.json")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--worlds", nargs="+", default=["warehouse", "clutter"])
    a = ap.parse_args(argv)
    warm_up()
    rng = np.random.default_rng(0)
    result: dict[str, Any] = {"worlds": {}, "cpus": os.cpu_count(),
                              "load_avg_1min_start": os.getloadavg()[0]}
    for wname in a.worlds:
        world = World.load(config_dir() / "worlds" / f"{wname}.toml", ROOM_LO, ROOM_HI,
                           radius_m=0.26)
        poses = []
        while len(poses) < 20:  # poses in free space, 0.3 m from every surface
            p = rng.uniform(ROOM_LO + 0.5, ROOM_HI - 0.5)
            d_obs, d_wall, _ = world.distances(p)
            if min(d_obs, d_wall) > 0.3:
                poses.append(make_state(p)[:3])
        rows = {}
        for preset in ("lidar16", "scan2d", "multiranger"):
            rows[preset] = measure(world, preset, a.repeats, np.array(poses))
            for name, r in rows[preset]["candidates"].items():
                print(f"{wname:10s} {preset:12s} {name:17s} "
                      + (f"{r['ms_per_scan']:9.4f} ms/scan {r['rays_per_s']:>12,} rays/s, "
                         f"range vs the kernel p99 {r['range_error_p99_m']:.1e} m, max "
                         f"{r['range_error_max_m']:.1e} m"
                         if r.get("available") else f"not installed ({r['why']})"))
        result["worlds"][wname] = {"obstacles": len(world.obstacles), "presets": rows}
    result["load_avg_1min_end"] = os.getloadavg()[0]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    print(f"written {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
