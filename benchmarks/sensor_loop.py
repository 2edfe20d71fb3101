"""The slave's 500 Hz loop with the range sensor on and off (docs/world.md).

``python -m benchmarks.sensor_loop [--runs 3] [--seconds 30] [--world warehouse]``
flies ``python -m master --spawn-slave --pilot hover --headless`` for ``--seconds`` per
run, once per sensor preset (``off`` first) per run, in the given world, and reports
from the slave's own summary the period error p50/p99 (median over the runs), the
overruns, and the sensor's scans, rays and compute time per scan. Writes
``build/sensor_loop.json``. ``--realtime`` asks for SCHED_FIFO for both loops (as
``python -m master --realtime`` does); ``--avoidance`` turns the slave's avoidance on
with each sensor. Run it alone: ``flock /tmp/quadtele-flight.lock python -m
benchmarks.sensor_loop``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.page_real import slave_figures

PRESETS = ("off", "multiranger", "scan2d", "lidar16")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly(seconds: float, world: str, preset: str, tmp: Path, ports: tuple[int, int],
        realtime: bool = False, avoidance: bool = False) -> dict[str, Any]:
    """One hover flight; the master's summary. ``avoidance``: the slave's avoidance on
    (it folds every scan into its sectors and its memory) with a sensor."""
    summary = tmp / f"{preset}.json"
    sets = [f'world.file="worlds/{world}.toml"', f'sensor.preset="{preset}"',
            f"link.master_port={ports[0]}", f"link.slave_port={ports[1]}",
            f'master.log_dir="{tmp}"',
            f'avoidance.enabled="{"on" if avoidance and preset != "off" else "off"}"']
    cmd = [sys.executable, "-m", "master", "--headless", "--spawn-slave", "--pilot", "hover",
           "--duration", str(seconds), "--summary", str(summary),
           *(["--realtime"] if realtime else []),
           *(a for s in sets for a in ("--set", s))]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=seconds + 120)
    return dict(json.loads(summary.read_text()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sensor_loop", description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--world", default="warehouse")
    ap.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    ap.add_argument("--realtime", action="store_true",
                    help="SCHED_FIFO for both loops (the master passes it to its slave)")
    ap.add_argument("--avoidance", action="store_true",
                    help="the slave's avoidance on with each sensor (off: the sensor alone)")
    ap.add_argument("--out", default="build/sensor_loop.json")
    a = ap.parse_args(argv)
    rows: dict[str, list[dict[str, Any]]] = {p: [] for p in a.presets}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        for run in range(a.runs):
            for preset in a.presets:
                s = fly(a.seconds, a.world, preset, Path(d), (free_udp_port(), free_udp_port()),
                        a.realtime, a.avoidance)
                sl = s.get("slave") or {}
                fig = slave_figures(sl) or {}
                fig.update(collisions=sl.get("collisions"), sensor=sl.get("sensor"),
                           cpu_percent=sl.get("cpu_percent"))
                rows[preset].append(fig)
                print(f"run {run + 1} {preset:12s} p50 {fig.get('period_error_p50_ms')} ms "
                      f"p99 {fig.get('period_error_p99_ms')} ms, overruns "
                      f"{fig.get('overruns_percent')} %, slave CPU {fig['cpu_percent']} %, "
                      f"sensor {fig['sensor']}", flush=True)
    out = {"world": a.world, "seconds": a.seconds, "runs": a.runs, "presets": {},
           "realtime": a.realtime, "avoidance": a.avoidance,
           "cpus": os.cpu_count(), "load_avg_1min_start": load0,
           "load_avg_1min_end": os.getloadavg()[0]}
    for preset, rs in rows.items():
        p99 = [r["period_error_p99_ms"] for r in rs]
        sens = [r["sensor"] for r in rs if r.get("sensor")]
        out["presets"][preset] = {
            "period_error_p99_ms_median": statistics.median(p99),
            "period_error_p99_ms_runs": p99,
            "period_error_p50_ms_median": statistics.median(r["period_error_p50_ms"] for r in rs),
            "overruns_percent_median": statistics.median(r["overruns_percent"] for r in rs),
            "slave_cpu_percent_median": statistics.median(r["cpu_percent"] for r in rs),
            "compute_ms_per_scan_p50_median": (statistics.median(
                s["compute_ms_per_scan_p50"] for s in sens) if sens else None),
            "rays_per_scan": sens[0]["rays_per_scan"] if sens else None,
            "runs": rs}
        print(f"{preset:12s} p99 median {out['presets'][preset]['period_error_p99_ms_median']}"
              f" ms (runs {p99})")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
