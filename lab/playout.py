"""``python -m lab.playout``: the tracking error against jitter for each playout.

Flies the scripted square with real processes (``python -m master --spawn-slave`` and
the user-space impairment relay) through ``delay D J`` (normal jitter J) and
``delay D J distribution pareto``, for each playout of ``[link] playout``:

* ``none`` (``"off"``): each reference used as it arrives, overtaken ones dropped;
* ``buffer`` (``"on"``): the completeness-first buffer (H near the 99th percentile);
* ``timeline`` (``"timeline"``): the references' trajectory played at t − H, H for the
  error, late ones extrapolated (:mod:`common.link.timeline`).

Each row: ``{base_delay_ms, jitter_ms, distribution, playout, lead, rms_m,
rms_shifted_m, phantom_rms_m, predicted_phantom_rms_m, delayed_phantom_rms_m,
states_received, refs_sent, dropped, dropped_fraction, h_up_ms, failsafes, exit_code}``
(the phantom errors: the way down, where ``buffer`` holds the states at the master and
the other two use each as it comes);
``dropped`` counts the references the slave could not use (stale at the endpoint for
``none``, plus the buffer's stale for ``buffer``, the timeline's stale for
``timeline``). Written to ``--out`` (JSON) with a figure of rms_m against the jitter,
one panel per base delay. One flight at a time by default (``--jobs``): quoted figures
fly alone (run it under ``flock /tmp/quadtele-flight.lock``; ``make playout`` does).

Usage::

    python -m lab.playout --out build/playout.json [--delays-ms 100,250]
        [--jitters 0,10,20,50,50p] [--playouts none,buffer,timeline] [--duration 25]
        [--lead on|off|auto] [--jobs 1] [--figure build/playout.png]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lab.delay_margin import fly_square

#: ``--playouts`` names → ``[link] playout``.
PLAYOUTS = {"none": "off", "buffer": "on", "timeline": "timeline"}


@dataclass(frozen=True)
class Point:
    """One flight of the sweep."""

    base_delay_ms: float
    jitter_ms: float
    distribution: str  # "normal" or "pareto"
    playout: str       # a key of PLAYOUTS

    @property
    def impairment(self) -> str:
        imp = f"delay {self.base_delay_ms:g}ms"
        if self.jitter_ms > 0:
            imp += f" {self.jitter_ms:g}ms"
            if self.distribution == "pareto":
                imp += " distribution pareto"
        return imp


def parse_points(delays: str, jitters: str, playouts: str) -> list[Point]:
    """The grid: ``--jitters`` items are ms, ``p`` marks the pareto distribution."""
    out = []
    names = [p.strip() for p in playouts.split(",") if p.strip()]
    bad = [p for p in names if p not in PLAYOUTS]
    if bad or not names:
        raise ValueError(f"--playouts items are {', '.join(PLAYOUTS)}, got {playouts!r}")
    for d in (x.strip() for x in delays.split(",") if x.strip()):
        base = float(d)
        if not 0 < base <= 2000:
            raise ValueError(f"--delays-ms items must be in (0, 2000] ms, got {d!r}")
        for j in (x.strip() for x in jitters.split(",") if x.strip()):
            pareto = j.endswith("p")
            jit = float(j[:-1] if pareto else j)
            if not 0 <= jit <= base:
                raise ValueError(f"--jitters items must be in [0, base delay] ms (a "
                                 f"trailing p for pareto), got {j!r}")
            if pareto and jit == 0:
                raise ValueError("a pareto jitter needs a spread > 0 ms")
            for p in names:
                out.append(Point(base, jit, "pareto" if pareto else "normal", p))
    return out


def dropped(slave: dict[str, Any], playout: str) -> int:
    """The references the slave could not use in this playout (module doc)."""
    stale = int((slave.get("rejected_by_reason") or {}).get("stale", 0))
    if playout == "timeline":
        return int((slave.get("timeline") or {}).get("stale", 0))
    if playout == "buffer":
        pb = (slave.get("delay") or {}).get("playout") or {}
        return stale + int(pb.get("stale", 0))
    return stale


def fly(pt: Point, duration_s: float, port: int, lead: str | None,
        work: Path) -> dict[str, Any]:
    """One flight; its row."""
    tag = (f"{pt.playout}-{pt.base_delay_ms:g}-{pt.jitter_ms:g}{pt.distribution[0]}-{port}")
    args = ["--set", f'link.playout="{PLAYOUTS[pt.playout]}"',
            *([] if lead is None else ["--lead", lead])]
    summary, proc = fly_square(args, pt.impairment, duration_s, port, work, tag)
    row: dict[str, Any] = {"base_delay_ms": pt.base_delay_ms, "jitter_ms": pt.jitter_ms,
                           "distribution": pt.distribution, "playout": pt.playout,
                           "impairment": pt.impairment, "exit_code": proc.returncode}
    if not summary.exists():
        row["error"] = f"exit {proc.returncode}: {proc.stderr[-400:]}"
        return row
    s = json.loads(summary.read_text())
    slave = s.get("slave") or {}
    sent = int(s.get("refs_sent") or 0)
    lost = dropped(slave, pt.playout)
    tl = slave.get("timeline") or {}
    pb = (slave.get("delay") or {}).get("playout") or {}
    lead = (s.get("control") or {}).get("lead")
    row.update(lead=lead not in (None, False, "off"), rms_m=s.get("rms_m"),
               rms_shifted_m=s.get("rms_shifted_m"),
               phantom_rms_m=s.get("rms_position_error_m"),
               predicted_phantom_rms_m=s.get("predicted_phantom_rms_m"),
               delayed_phantom_rms_m=s.get("delayed_phantom_rms_m"),
               states_received=s.get("states_received"),
               refs_sent=sent, dropped=lost,
               dropped_fraction=round(lost / sent, 5) if sent else None,
               h_up_ms=tl.get("H_ms") if pt.playout == "timeline" else pb.get("H_ms"),
               extrapolated_fraction=tl.get("extrapolated_fraction"),
               failsafes=sum((slave.get("failsafe_events") or {}).values()))
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """A Markdown table of rms_m: one line per (base delay, jitter), one column per
    playout."""
    names = [p for p in PLAYOUTS if any(r["playout"] == p for r in rows)]
    keys = sorted({(r["base_delay_ms"], r["distribution"] == "pareto", r["jitter_ms"])
                   for r in rows})
    lines = ["| link | " + " | ".join(f"{n} rms_m (dropped)" for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for base, pareto, jit in keys:
        cells = []
        for n in names:
            r = next((r for r in rows if r["playout"] == n and r["base_delay_ms"] == base
                      and (r["distribution"] == "pareto") == pareto
                      and r["jitter_ms"] == jit), None)
            if r is None or r.get("rms_m") is None:
                cells.append("—")
            else:
                frac = r.get("dropped_fraction")
                cells.append(f"{r['rms_m']:.3f} ({100 * (frac or 0.0):.1f} %)"
                             + (" FS" if r.get("failsafes") else ""))
        link = f"delay {base:g}ms" + (f" {jit:g}ms" if jit else "") + (" pareto" if pareto
                                                                       else "")
        lines.append(f"| `{link}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bases = sorted({r["base_delay_ms"] for r in rows})
    fig, axes = plt.subplots(1, len(bases), figsize=(5.2 * len(bases), 4.0), squeeze=False)
    for ax, base in zip(axes[0], bases, strict=True):
        ticks = sorted({(r["distribution"] == "pareto", r["jitter_ms"]) for r in rows
                        if r["base_delay_ms"] == base})
        labels = [f"{j:g}" + (" pareto" if p else "") for p, j in ticks]
        for name in PLAYOUTS:
            ys = []
            for p, j in ticks:
                r = next((r for r in rows if r["playout"] == name
                          and r["base_delay_ms"] == base and r["jitter_ms"] == j
                          and (r["distribution"] == "pareto") == p), None)
                ys.append(float("nan") if r is None or r.get("rms_m") is None
                          else r["rms_m"])
            ax.plot(range(len(ticks)), ys, "o-", label=name)
        ax.set_xticks(range(len(ticks)), labels)
        ax.set_xlabel("jitter (ms)")
        ax.set_ylabel("rms_m: real against virtual at the same instant (m)")
        ax.set_title(f"delay {base:g} ms each way")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("The scripted square through the relay: tracking error by playout")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.playout", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="build/playout.json")
    ap.add_argument("--figure", default=None, help="PNG (default: next to --out)")
    ap.add_argument("--delays-ms", default="100,250", help="base delays each way")
    ap.add_argument("--jitters", default="0,10,20,50,50p",
                    help="jitters (ms, comma-separated; a trailing p: pareto)")
    ap.add_argument("--playouts", default="none,buffer,timeline")
    ap.add_argument("--duration", type=float, default=25.0)
    ap.add_argument("--lead", choices=("on", "off", "auto"), default=None,
                    help="the master's reference lead (default: the config's)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--port-base", type=int, default=48900)
    a = ap.parse_args(argv)
    if not 0 < a.duration <= 60:
        ap.error("--duration must be in (0, 60] s")
    if not 1 <= a.jobs <= 4:
        ap.error("--jobs must be 1 to 4")
    try:
        points = parse_points(a.delays_ms, a.jitters, a.playouts)
    except ValueError as exc:
        ap.error(str(exc))
    from tqdm import tqdm

    out, fig = Path(a.out), Path(a.figure) if a.figure else Path(a.out).with_suffix(".png")
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="playout-sweep-") as tmp, \
            ThreadPoolExecutor(a.jobs) as pool, \
            tqdm(total=len(points), unit="flight", desc="playout sweep") as bar:
        futs = {pool.submit(fly, pt, a.duration, a.port_base + 10 * i, a.lead, Path(tmp)): pt
                for i, pt in enumerate(points)}
        for f in as_completed(futs):
            r = f.result()
            rows.append(r)
            bar.set_postfix_str(f"{r['playout']} {r['impairment']}: rms "
                                f"{r.get('rms_m')}")
            bar.update()
    rows.sort(key=lambda r: (r["base_delay_ms"], r["distribution"], r["jitter_ms"],
                             list(PLAYOUTS).index(r["playout"])))
    doc = {"rows": rows, "duration_s": a.duration, "lead": a.lead, "figure": str(fig),
           "table": table(rows)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    figure(rows, fig)
    print(doc["table"])
    print(f"playout: {out}, {fig}")
    failed = [r for r in rows if "error" in r]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
