"""The operator page's cost with the REAL master: ``python -m benchmarks.page --real``.

Three runs of ``python -m master --spawn-slave --pilot square`` (the scripted square, so
the scene moves), each ``--duration`` seconds of link time:

1. ``headless``   — ``--headless``: no page at all;
2. ``ui-idle``    — the page served, no browser;
3. ``ui-browser`` — one headless Chromium tab connected (chase camera);
4. (``--phases ...,ui-browser-realtime``) the same with the master's ``--realtime``
   (SCHED_FIFO for the master's loop thread, and ``slave --realtime`` for the slave it
   spawns).

For each run, from the master's summary: its 100 Hz loop (achieved rate, tick period
p50/p99/max, *overruns* = ticks that started more than one period late, ticks that
had to skip simulated time), the virtual drone's simulation rate (RK4 steps per second
of wall time, 1 kHz nominal); from the slave's own end-of-run summary its 500 Hz loop
over the whole run (``slave``: rate, period error p50/p99/max, overruns and their share
of the ticks, whether SCHED_FIFO was granted); and the page's render thread (tick
rate, work per tick, snapshots drawn per second). With the browser, measured *in the
page*: WebSocket frames per second, the rate of pose updates of the virtual drone
(``/virtual``) and of the phantom (``/phantom``) that reach the browser — the scene
update rate the operator sees — and the page's requestAnimationFrame rate.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.process import stop_process
from lab.browser import CHROMIUM, CHROMIUM_ARGS, renice_browser

log = logging.getLogger("benchmarks.page_real")

_URL_RE = re.compile(r"^UI: (http://127\.0\.0\.1:\d+)")
_SUMMARY_KEYS = ("duration_s", "loop_hz", "loop_period_ms_p50", "loop_period_ms_p99",
                 "loop_period_ms_max", "loop_overruns", "loop_max_late_ms", "late_ticks",
                 "sim_steps_per_s", "slave_loop_hz", "slave_period_error_p99_ms",
                 "slave_overruns", "rms_position_error_m", "states_received", "refs_sent")


def _free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _decode_window(payload: bytes) -> list[dict[str, Any]]:
    """One viser WebSocket frame → its messages (16-byte header, zstd msgpack, buffers)."""
    import msgpack
    import zstandard

    n_inner = int.from_bytes(payload[0:8], "little")
    n_comp = int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(payload[16:16 + n_comp],
                                                    max_output_size=n_inner)
    return list(msgpack.unpackb(inner, raw=False, strict_map_key=False).get("messages", ()))


class _PageProbe:
    """Chromium on the page; counts what the server pushes, per arrival time."""

    def __init__(self, renice: bool = True) -> None:
        self.renice = renice
        self.reniced = 0
        self.frames: list[float] = []
        self.updates: dict[str, list[float]] = {"/virtual": [], "/phantom": []}
        self.fps: float | None = None
        self.error: str | None = None
        self.ready = threading.Event()
        self.stop = threading.Event()

    def _on_frame(self, payload: bytes | str) -> None:
        t = time.monotonic()
        if isinstance(payload, str):
            return
        self.frames.append(t)
        try:
            msgs = _decode_window(payload)
        except Exception:  # not a viser window: counted as a frame only
            return
        seen = {m.get("name") for m in msgs if m.get("type") in ("SetPositionMessage",
                                                                 "SetOrientationMessage")}
        for name, times in self.updates.items():
            if name in seen:
                times.append(t)

    def run(self, url: str, seconds: float) -> None:
        try:
            from playwright.sync_api import sync_playwright

            with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
                ctx = pw.chromium.launch_persistent_context(
                    profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                    viewport={"width": 1400, "height": 900})
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.on("websocket", lambda ws: ws.on("framereceived", self._on_frame))
                stop_renice = threading.Event()

                def renice_loop() -> None:
                    while self.renice and not stop_renice.wait(0.5):
                        self.reniced += renice_browser(profile)

                threading.Thread(target=renice_loop, daemon=True).start()
                page.goto(url)
                page.get_by_text("(B) Top view following the drone").first.wait_for(
                    state="visible", timeout=60000)
                self.ready.set()
                self.fps = page.evaluate(
                    """(ms) => new Promise(res => { let n = 0; const t0 = performance.now();
                    function f() { n++; if (performance.now() - t0 < ms)
                    requestAnimationFrame(f); else res(n / ((performance.now() - t0) / 1000)); }
                    requestAnimationFrame(f); })""", int(seconds * 1000))
                self.stop.wait(seconds + 30)
                stop_renice.set()
                ctx.close()
        except Exception as exc:  # reported in the results
            self.error = repr(exc)
            self.ready.set()


def _rate(times: list[float], t0: float, t1: float) -> dict[str, float | None]:
    t = np.array([x for x in times if t0 <= x <= t1])
    if len(t) < 2 or t1 <= t0:
        return {"per_s": None, "gap_ms_p50": None, "gap_ms_p99": None, "gap_ms_max": None}
    gaps = np.diff(t) * 1e3
    return {"per_s": round(len(t) / (t1 - t0), 2),
            "gap_ms_p50": round(float(np.percentile(gaps, 50)), 1),
            "gap_ms_p99": round(float(np.percentile(gaps, 99)), 1),
            "gap_ms_max": round(float(gaps.max()), 1)}


def run_master(phase: str, seconds: float, workdir: Path,
               extra_sets: tuple[str, ...] = ()) -> dict[str, Any]:
    """One master run; ``phase`` is headless, ui-idle, ui-browser,
    ui-browser-root-priority (Chromium left at the raised priority it takes as root) or
    ui-browser-realtime (the master's loop thread with ``--realtime``, SCHED_FIFO)."""
    out_dir = workdir / phase
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = out_dir / "summary.json"
    sets = [f"link.master_port={_free_port()}", f"link.slave_port={_free_port()}",
            f"link.zenoh_port={_free_port(socket.SOCK_STREAM)}", "ui.port=0",
            f'master.log_dir="{out_dir}"', *extra_sets]
    cmd = [sys.executable, "-m", "master", "--spawn-slave", "--pilot", "square",
           "--duration", str(seconds), "--summary", str(summary),
           *[a for s in sets for a in ("--set", s)]]
    if phase == "headless":
        cmd.append("--headless")
    if phase.endswith("-realtime"):
        cmd.append("--realtime")
    browser = phase.startswith("ui-browser")
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "PYTHONUNBUFFERED": "1"}
    log.info("phase %s: %s s of the square", phase, seconds)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    probe: _PageProbe | None = None
    th: threading.Thread | None = None
    res: dict[str, Any] = {}
    try:
        if browser:
            url = None
            deadline = time.monotonic() + 60
            while url is None and time.monotonic() < deadline and proc.poll() is None:
                with contextlib.suppress(queue.Empty):
                    if m := _URL_RE.search(lines.get(timeout=0.2)):
                        url = m.group(1)
            if url is None:
                raise RuntimeError("the master printed no UI URL")
            probe = _PageProbe(renice=phase != "ui-browser-root-priority")
            th = threading.Thread(target=probe.run, args=(url, seconds), daemon=True)
            th.start()
            probe.ready.wait(90)
            t_ready = time.monotonic()
        proc.wait(timeout=seconds + 90)
        t_end = time.monotonic()
        if probe is not None and th is not None:
            probe.stop.set()
            th.join(60)
            t0 = t_ready + 1.0  # the page is up and its first frames are drawn
            res["page"] = {"connected_s": round(t_end - t0, 2),
                           "ws_frames": _rate(probe.frames, t0, t_end),
                           "virtual_pose_updates": _rate(probe.updates["/virtual"], t0, t_end),
                           "phantom_pose_updates": _rate(probe.updates["/phantom"], t0, t_end),
                           "raf_fps": None if probe.fps is None else round(probe.fps, 1),
                           "browser_threads_reniced": probe.reniced,
                           "error": probe.error}
    finally:
        stop_process(proc, grace_s=20.0, signals=(signal.SIGINT, signal.SIGKILL), group=True,
                     name="master")
    s = json.loads(summary.read_text())
    res["master"] = {k: s.get(k) for k in _SUMMARY_KEYS}
    if "ui" in s:
        ui = s["ui"]
        dur = float(s.get("session_s") or s.get("duration_s") or seconds)
        res["render"] = {**ui, "snapshots_per_s": round(ui["snapshots_seen"] / dur, 2)}
    res["slave"] = slave_figures(s.get("slave"))
    res["exit_code"] = proc.returncode
    return res


def slave_figures(slave: dict[str, Any] | None) -> dict[str, Any] | None:
    """The slave's loop over its whole run, from its own summary (None if it wrote none):
    rate, period error p50/p99/max (ms), overruns and their percentage of the ticks,
    real-time scheduling asked for / granted."""
    if not slave:
        return None
    loop = slave.get("loop") or {}
    ticks = int(loop.get("ticks") or 0)
    overruns = slave.get("overruns")
    rt = slave.get("realtime") or {}
    return {"loop_hz": slave.get("loop_hz"),
            "period_error_p50_ms": slave.get("period_error_p50_ms"),
            "period_error_p99_ms": slave.get("period_error_p99_ms"),
            "period_error_max_ms": loop.get("period_error_max_ms"),
            "ticks": ticks, "overruns": overruns,
            "overruns_percent": (round(100.0 * overruns / ticks, 3)
                                 if ticks and overruns is not None else None),
            "resyncs": loop.get("resyncs"),
            "realtime_requested": rt.get("requested"), "realtime_granted": rt.get("granted"),
            "failsafe_events": slave.get("failsafe_events")}


def run(seconds: float, phases: list[str], extra_sets: tuple[str, ...] = ()
        ) -> dict[str, Any]:
    out: dict[str, Any] = {"cpus": os.cpu_count(), "load_avg_1min_start": os.getloadavg()[0],
                           "seconds": seconds, "sets": list(extra_sets)}
    with tempfile.TemporaryDirectory(prefix="ui-bench-") as tmp:
        for phase in phases:
            out[phase] = run_master(phase, seconds, Path(tmp), extra_sets)
    out["load_avg_1min_end"] = os.getloadavg()[0]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.page --real")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--phases", default="headless,ui-idle,ui-browser,ui-browser-realtime",
                    help="ui-browser-realtime is how `make run` runs (master --realtime, "
                         "slave --realtime)")
    ap.add_argument("--out", default="build/ui_bench_real.json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to the master (e.g. ui.render_hz=40)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    res = run(args.seconds, [p.strip() for p in args.phases.split(",") if p.strip()],
              tuple(args.set))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    sys.stdout.write(json.dumps(res, indent=2) + "\n")
    for phase in (k for k in res if isinstance(res[k], dict) and "master" in res[k]):
        sl = res[phase].get("slave") or {}
        sys.stdout.write(f"{phase}: slave {sl.get('loop_hz')} Hz, period error p99 "
                         f"{sl.get('period_error_p99_ms')} ms, overruns {sl.get('overruns')} "
                         f"({sl.get('overruns_percent')} %), SCHED_FIFO "
                         f"{sl.get('realtime_granted')}; master loop "
                         f"{res[phase]['master'].get('loop_hz')} Hz\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
