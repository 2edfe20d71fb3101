"""``python -m lab.delay_margin``: the live delay margin of each control configuration.

Flies the scripted square with real processes (``python -m master --spawn-slave`` and
the user-space impairment relay) over a range of constant delays, for each
configuration {onboard, lead off/on} and {ground, predictor none/ftc}, and writes rows

    {control, predictor, lead, impairment, loop_delay_ms, rms_m, rms_shifted_m, max_m,
     diverged, failsafe}

to ``--out`` (JSON), with a figure of rms_m (onboard) / rms_shifted_m (ground) against
the loop delay next to the analytic margin of the linearised ground loop
(:func:`common.control.ground_loop.delay_margin_s`). Ground flights use a fixed playout
of (delay + jitter + ``--playout-margin-ms``) each way, so the loop delay is constant.

Each flight takes ``--duration`` s (≤ 60); ``--jobs`` flights run at once (default 2),
all under ``flock /tmp/quadtele-flight.lock`` when ``--lock`` is given (the Makefile does).

Usage::

    python -m lab.delay_margin --out build/compensation.json [--delays-ms 0,50,100]
        [--jitter-ms 0] [--configs ground:none,ground:ftc,onboard:off,onboard:on]
        [--duration 40] [--jobs 2] [--figure build/compensation.png]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "default.toml"


#: The default sweep: ``control:option[:delay_scale]=delays each way (ms, "/"-separated)``.
#: Ground without a predictor in 10 ms steps each way up to a little past its edge, FTC
#: to ≈ 10× that delay, FTC with the delay estimate 20 % short and 20 % long around 3×
#: that edge, onboard lead off and on.
DEFAULT_CONFIGS = ("ground:none=0/10/20/30/40/50/75,ground:ftc=0/50/150/250/350/450,"
                   "ground:ftc:0.8=150/200/225/250/275,ground:ftc:1.2=150/175/185/200/225/250,"
                   "onboard:off=0/100/200,onboard:on=0/100/200")


def parse_configs(text: str, default_delays: list[float]) -> list[tuple[str, str, float, float]]:
    """``control:option[:scale][=d1/d2…]`` items → (control, option, scale, delay) points."""
    points = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        spec, _, ds = item.partition("=")
        parts = spec.split(":")
        if len(parts) not in (2, 3) or parts[0] not in ("ground", "onboard") or \
                parts[1] not in (("none", "ftc") if parts[0] == "ground" else ("off", "on")):
            raise ValueError(f"--configs items are ground:none|ftc[:scale][=d/d…] or "
                             f"onboard:off|on[=d/d…], got {item!r}")
        scale = float(parts[2]) if len(parts) == 3 else 1.0
        delays = [float(d) for d in ds.split("/")] if ds else default_delays
        points += [(parts[0], parts[1], scale, d) for d in delays]
    return points


def stability_edges(rows: list[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per configuration: the largest loop delay flown stable with every smaller one
    stable too (``stable_to_ms``) and the smallest that diverged (``fails_at_ms``)."""
    out: dict[str, dict[str, float | None]] = {}
    for key in sorted({config_name(r) for r in rows}):
        pts = sorted((r["delay_ms_each_way"], r.get("loop_delay_ms"), r["diverged"])
                     for r in rows if config_name(r) == key)
        stable_to = fails_at = None
        for _, loop, dv in pts:
            if dv:
                fails_at = loop
                break
            stable_to = loop
        out[key] = {"stable_to_ms": stable_to, "fails_at_ms": fails_at}
    return out


def config_name(r: dict[str, Any]) -> str:
    if r["control"] == "ground":
        sc = r.get("delay_scale", 1.0)
        return f"ground {r['predictor']}" + ("" if sc == 1.0 else f" scale {sc:g}")
    return f"onboard lead {'on' if r['lead'] else 'off'}"


def flight_args(control: str, option: str, delay_ms: float, jitter_ms: float,
                playout_margin_ms: float, scale: float = 1.0) -> tuple[list[str], str]:
    """(master arguments, impairment string) of one sweep point."""
    imp = f"delay {delay_ms:g}ms {jitter_ms:g}ms" if delay_ms > 0 else ""
    args = ["--control", control]
    if scale != 1.0:
        args += ["--set", f"control.delay_scale={scale:g}"]
    if control == "ground":
        H = delay_ms + jitter_ms + playout_margin_ms
        args += ["--predictor", option, "--set", 'link.playout="on"',
                 "--set", f"link.playout_ms={H:g}"]
    else:
        args += ["--lead", option]
    return args, imp


def fly_square(args: list[str], imp: str, duration_s: float, port: int, work: Path,
               tag: str) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """The scripted square with real processes (``python -m master --spawn-slave``, the
    relay for ``imp`` when given) for ``duration_s`` on ports ``port`` … ``port + 2``, its
    logs under ``work/tag``: where its summary goes (missing if it wrote none) and the run."""
    summary = work / f"{tag}.json"
    cmd = [sys.executable, "-m", "master", "--config", str(CONFIG), "--headless",
           "--pilot", "square", "--spawn-slave", "--duration", f"{duration_s:g}",
           "--summary", str(summary), "--set", f"link.master_port={port}",
           "--set", f"link.slave_port={port + 1}", "--set", f"link.zenoh_port={port + 2}",
           "--set", f'master.log_dir="{work / tag}"', *args]
    if imp:
        cmd += ["--impair", imp]
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "PYTHONPATH": str(ROOT)}
    return summary, subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                                   timeout=duration_s + 90)


def fly(control: str, option: str, delay_ms: float, jitter_ms: float, duration_s: float,
        port: int, playout_margin_ms: float, work: Path, scale: float = 1.0) -> dict[str, Any]:
    """One flight; its row."""
    args, imp = flight_args(control, option, delay_ms, jitter_ms, playout_margin_ms, scale)
    tag = f"{control}-{option}-{scale:g}-{delay_ms:g}-{port}"  # the port: a point flown twice
    summary, proc = fly_square(args, imp, duration_s, port, work, tag)
    row: dict[str, Any] = {"control": control,
                           "predictor": option if control == "ground" else "none",
                           "lead": option == "on" if control == "onboard" else False,
                           "impairment": imp or "none", "delay_ms_each_way": delay_ms,
                           "delay_scale": scale}
    if not summary.exists():
        row.update(error=f"exit {proc.returncode}: {proc.stderr[-400:]}", diverged=True,
                   failsafe=True)
        return row
    s = json.loads(summary.read_text())
    c = s.get("control", {})
    loop = c.get("loop_delay_ms_p50")
    if loop is None:  # onboard: the loop delay the reference sees is the up-link part
        loop = c.get("h_up_ms")
    row.update(loop_delay_ms=loop, h_up_ms=c.get("h_up_ms"), rms_m=s.get("rms_m"),
               rms_shifted_m=s.get("rms_shifted_m"), max_m=s.get("max_m"),
               diverged=bool(s.get("diverged")),
               failsafe=bool(s.get("failsafe_events") or s.get("ground_fallback")),
               mission_done=s.get("mission_done"), exit_code=proc.returncode,
               ground_fallbacks=_slave_ground(summary.with_suffix(".slave.json")))
    return row


def _slave_ground(path: Path) -> dict[str, Any] | None:
    """The slave's ground-control record (fallback reasons), if it wrote one."""
    try:
        g = json.loads(path.read_text()).get("ground")
    except (OSError, ValueError):
        return None
    return None if g is None else g.get("fallbacks")


def figure(rows: list[dict[str, Any]], path: Path, margin_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.4))
    keys = sorted({config_name(r) for r in rows})
    for k in keys:
        pts = sorted((r["loop_delay_ms"], r["rms_shifted_m"] if r["control"] == "ground"
                      else r["rms_m"], r["diverged"]) for r in rows
                     if config_name(r) == k
                     and r.get("loop_delay_ms") is not None and r.get("rms_m") is not None)
        if not pts:
            continue
        label = k + (" (rms_shifted_m)" if k.startswith("ground") else " (rms_m)")
        xs, ys, dv = zip(*pts, strict=True)
        line, = ax.plot(xs, ys, "o-", label=label)
        ax.plot([x for x, d in zip(xs, dv, strict=True) if d],
                [y for y, d in zip(ys, dv, strict=True) if d], "x", ms=12,
                color=line.get_color())
    ax.axvline(1e3 * margin_s, ls="--", color="grey",
               label=f"analytic margin h* = {margin_s:.3f} s (ground, no predictor)")
    ax.set_xlabel("loop delay (ms): ground H_up + H_down; onboard ĥ_up")
    ax.set_ylabel("position error RMS (m)")
    ax.set_yscale("log")
    ax.set_title("Live delay compensation on the square (x = diverged / fallback)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def merge(paths: list[str], out: Path, fig: Path | None) -> int:
    """Join earlier runs' rows (a later run's row replaces an equal point's)."""
    from common.config import ConfigFile
    from master.delay_compensation import Compensation

    by_point: dict[tuple[Any, ...], dict[str, Any]] = {}
    doc: dict[str, Any] = {}
    for p in paths:
        doc = json.loads(Path(p).read_text())
        for r in doc["rows"]:
            by_point[(config_name(r), r["delay_ms_each_way"])] = r
    rows = sorted(by_point.values(), key=lambda r: (r["control"], r["predictor"], r["lead"],
                                                    r.get("delay_scale", 1.0),
                                                    r["delay_ms_each_way"]))
    fig = fig or out.with_suffix(".png")
    margins = Compensation(ConfigFile.load(CONFIG), 0.01).delay_margins_s()
    doc.update(rows=rows, edges=stability_edges(rows), figure=str(fig), merged_from=paths,
               analytic_delay_margin_s=margins)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    figure(rows, fig, margins["x"])
    for k, e in doc["edges"].items():
        print(f"edge: {k:24s} stable to {e['stable_to_ms']} ms loop delay, "
              f"fails at {e['fails_at_ms']} ms")
    print(f"compensation: {out}, {fig}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.delay_margin", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="build/compensation.json")
    ap.add_argument("--figure", default=None, help="PNG (default: next to --out)")
    ap.add_argument("--delays-ms", default="0,50,100,150,200",
                    help="constant delays each way (comma-separated), for --configs items "
                         "without their own =d/d/…")
    ap.add_argument("--jitter-ms", type=float, default=0.0)
    ap.add_argument("--configs", default=DEFAULT_CONFIGS,
                    help="control:option[:delay_scale][=d/d/…] items, comma-separated")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--playout-margin-ms", type=float, default=10.0)
    ap.add_argument("--port-base", type=int, default=48600)
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="fly nothing: join the rows of earlier runs into --out (and its "
                         "figure and edges)")
    a = ap.parse_args(argv)
    if not 0 < a.duration <= 60:
        ap.error("--duration must be in (0, 60] s")
    delays = [float(d) for d in a.delays_ms.split(",") if d.strip()]
    if a.merge:
        return merge(a.merge, Path(a.out), Path(a.figure) if a.figure else None)
    try:
        points = parse_configs(a.configs, delays)
    except ValueError as exc:
        ap.error(str(exc))
    from tqdm import tqdm

    from common.config import ConfigFile
    from master.delay_compensation import Compensation

    comp = Compensation(ConfigFile.load(CONFIG), 0.01)
    margin = comp.delay_margins_s()["x"]
    print(f"compensation: analytic delay margin of the linearised ground loop "
          f"h* = {margin:.3f} s (x, y), {comp.delay_margins_s()['z']:.3f} s (z)", flush=True)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="compensation-") as tmp, \
            ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        futs = [pool.submit(fly, c, o, d, a.jitter_ms, a.duration, a.port_base + 10 * i,
                            a.playout_margin_ms, Path(tmp), sc) for i, (c, o, sc, d) in
                enumerate(points)]
        for f in tqdm(as_completed(futs), total=len(futs), desc="flights", unit="flight"):
            rows.append(f.result())
    rows.sort(key=lambda r: (r["control"], r["predictor"], r["lead"], r["delay_scale"],
                             r["delay_ms_each_way"]))
    edges = stability_edges(rows)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = Path(a.figure) if a.figure else out.with_suffix(".png")
    doc = {"analytic_delay_margin_s": comp.delay_margins_s(), "duration_s": a.duration,
           "jitter_ms": a.jitter_ms, "figure": str(fig), "edges": edges, "rows": rows}
    out.write_text(json.dumps(doc, indent=2) + "\n")
    figure(rows, fig, margin)
    for r in rows:
        print(f"{config_name(r):24s} "
              f"{r['impairment']:22s} loop={r.get('loop_delay_ms')} ms "
              f"rms={r.get('rms_m')} shifted={r.get('rms_shifted_m')} max={r.get('max_m')} "
              f"diverged={r['diverged']} failsafe={r['failsafe']}")
    for k, e in edges.items():
        print(f"edge: {k:24s} stable to {e['stable_to_ms']} ms loop delay, "
              f"fails at {e['fails_at_ms']} ms", flush=True)
    print(f"compensation: {out}, {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
