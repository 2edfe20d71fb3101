"""Measure what the operator page costs the master, and how fast it updates.

    python -m benchmarks.page [--seconds 10] [--loop-hz 1000] [--out build/ui_bench.json]
    python -m benchmarks.page --real [--seconds 20] [--out build/ui_bench_real.json]

``--real`` measures the real master and slave instead (:mod:`benchmarks.page_real`).
Without it:

Three phases of the same 1 kHz stand-in simulation loop (a thread doing ~30 µs of
numpy work per step and publishing a fresh :class:`UiSnapshot` every step):

1. ``baseline``  — no UI at all;
2. ``ui-idle``   — the UI serving, render thread running, no browser;
3. ``ui-browser`` — one headless Chromium tab connected (chase camera).

For each: the loop's period statistics (p50, p99, max, share of steps later than 2×
the period), the cost of building a snapshot and of ``publish()`` for the caller, and
the render thread's own numbers (tick rate, work per tick, top-view refresh cost).
With the browser, the page's own frame rate (requestAnimationFrame) is reported too.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from common.config import DEFAULT_CONFIG, ConfigFile
from common.control.workspace import Workspace
from common.maths.quaternion import from_axis_angle
from lab.browser import CHROMIUM, CHROMIUM_ARGS
from master.ui.app import OperatorUI
from master.ui.config import UiConfig
from master.ui.snapshot import UiSnapshot

log = logging.getLogger("benchmarks.page")



def _loop(ui: OperatorUI | None, seconds: float, hz: float) -> dict[str, float]:
    """A fixed-rate loop like the master's: work, build a snapshot, publish."""
    period = 1.0 / hz
    rng = np.random.default_rng(0)
    state = rng.normal(size=13)
    A = rng.normal(size=(13, 13)) * 0.01
    periods: list[float] = []
    build: list[float] = []
    pub: list[float] = []
    t0 = time.perf_counter()
    next_t = t0
    last = t0
    while True:
        now = time.perf_counter()
        if now - t0 > seconds:
            break
        periods.append(now - last)
        last = now
        for _ in range(4):  # ~ an RK4 step's worth of small numpy work
            state = state + 1e-3 * (A @ state)
        t = now - t0
        p = np.array([2.0 * math.cos(0.4 * t), 1.2, 2.0 * math.sin(0.4 * t)])
        a = time.perf_counter()
        snap = UiSnapshot(t_s=t, virtual_position=p,
                          virtual_attitude=from_axis_angle([0.0, 1.0, 0.0], 0.4 * t),
                          rotor_speeds=np.full(4, 270.0), thrust_n=4.1,
                          phantom_position=p - 0.1, phantom_attitude=(1.0, 0.0, 0.0, 0.0),
                          link={"state": "up", "rtt_ms": 20.0, "loss": 0.0},
                          slave_mode="flying")
        b = time.perf_counter()
        if ui is not None:
            ui.publish(snap)
        c = time.perf_counter()
        build.append(b - a)
        pub.append(c - b)
        next_t += period
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            next_t = time.perf_counter()
    per = np.array(periods[1:]) * 1e3
    return {
        "steps": float(len(per)),
        "achieved_hz": float(len(per) / seconds),
        "period_p50_ms": float(np.percentile(per, 50)),
        "period_p99_ms": float(np.percentile(per, 99)),
        "period_max_ms": float(per.max()),
        "late_fraction": float(np.mean(per > 2e3 * period)),
        "snapshot_build_us": float(np.median(build) * 1e6),
        "publish_us_median": float(np.median(pub) * 1e6),
        "publish_us_max": float(np.max(pub) * 1e6),
    }


def _browser(url: str, seconds: float, result: dict[str, Any], ready: threading.Event) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
        page.goto(url)
        page.get_by_text("(B) Top view following the drone").first.wait_for(state="visible",
                                                                           timeout=60000)
        ready.set()
        result["page_fps"] = page.evaluate(
            """(ms) => new Promise(res => { let n = 0; const t0 = performance.now();
            function f() { n++; if (performance.now() - t0 < ms) requestAnimationFrame(f);
            else res(n / ((performance.now() - t0) / 1000)); } requestAnimationFrame(f); })""",
            int(seconds * 1000))
        browser.close()


def run(seconds: float, loop_hz: float, separate: bool = True) -> dict[str, Any]:
    cf = ConfigFile.load(DEFAULT_CONFIG)
    ws = Workspace.from_section(cf.section("workspace"))
    cfg = UiConfig.from_section(cf.section("ui", required=False))
    cfg = UiConfig(**{**asdict(cfg), "port": 0, "separate_process": separate})
    out: dict[str, Any] = {"load_avg_1min_start": os.getloadavg()[0], "cpus": os.cpu_count(),
                           "render_hz_config": cfg.render_hz, "image_hz_config": cfg.image_hz}
    log.info("phase baseline (%.0f s)", seconds)
    out["baseline"] = _loop(None, seconds, loop_hz)
    ui = OperatorUI(cfg, ws, lambda c: None)
    url = ui.start()
    try:
        log.info("phase ui-idle (%.0f s)", seconds)
        out["ui-idle"] = _loop(ui, seconds, loop_hz)
        out["ui-idle"]["render"] = asdict(ui.stats())
        if os.access(CHROMIUM, os.X_OK):
            res: dict[str, Any] = {}
            ready = threading.Event()
            th = threading.Thread(target=_browser, args=(url, seconds, res, ready), daemon=True)
            th.start()
            ready.wait(90)
            time.sleep(1.0)
            log.info("phase ui-browser (%.0f s)", seconds)
            f0 = ui.stats().frames
            i0 = ui.stats().image_frames
            out["ui-browser"] = _loop(ui, seconds, loop_hz)
            s = ui.stats()
            out["ui-browser"]["render"] = asdict(s)
            out["ui-browser"]["render"]["ticks_per_s_in_phase"] = (s.frames - f0) / seconds
            out["ui-browser"]["render"]["images_per_s_in_phase"] = (s.image_frames - i0) / seconds
            th.join(seconds + 30)
            out["ui-browser"]["page_fps"] = res.get("page_fps")
        else:
            log.warning("no %s: browser phase skipped", CHROMIUM)
    finally:
        ui.stop()
    out["load_avg_1min_end"] = os.getloadavg()[0]
    return out


def main(argv: list[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if "--real" in args_in:
        from benchmarks import page_real

        return page_real.main([a for a in args_in if a != "--real"])
    ap = argparse.ArgumentParser(prog="python -m benchmarks.page")
    ap.add_argument("--real", action="store_true",
                    help="the real master and slave instead (benchmarks.page_real; "
                         "python -m benchmarks.page --real --help for its flags)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--loop-hz", type=float, default=1000.0)
    ap.add_argument("--mode", choices=("process", "thread"), default="process",
                    help="page in its own process (default) or in threads of this one")
    ap.add_argument("--out", default="build/ui_bench.json")
    args = ap.parse_args(args_in)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    res = run(args.seconds, args.loop_hz, separate=args.mode == "process")
    res["mode"] = args.mode
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
