"""``python -m lab.plots.delay``: true, delayed and predicted real position over time.

The figure of the predictive display (design §9): the real drone's position as the slave
recorded it (the truth), the phantom the operator sees (the latest state report, one
down-link delay old) and the predicted phantom (the report rolled forward to now), all
in V and in the master's clock. Inputs are what a flight with ``--spawn-slave
--summary FILE`` leaves next to the summary::

    python -m master --headless --pilot square --spawn-slave --impair "delay 150ms" \\
        --summary build/pred.json --duration 25
    python -m lab.plots.delay build/pred.json --out figures/predictive_display.png

(``build/pred.phantoms.npz``: the master's timelines; ``build/pred.slave.truth.npz``: the
slave's record; the clock offset from the summary maps the truth into the master's clock.)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from common.maths.frames import vector_r_to_v
from master.prediction import truth_in_master_clock


class NoCountedFlightError(ValueError):
    """The master's timelines are empty: its flight was never counted."""


def load(summary_path: Path) -> dict[str, np.ndarray | dict]:
    """Timelines (s from the first sample), positions in V: truth, delayed, predicted."""
    summary = json.loads(summary_path.read_text())
    phantoms = summary_path.with_suffix(".phantoms.npz")
    with np.load(phantoms) as z:
        t, pred, delayed = z["t_ns"], z["pred_v"], z["delayed_v"]
    if t.size == 0:
        raise NoCountedFlightError(
            f"{phantoms} has no samples: the master records them while the flight is "
            "counted (the slave flying, the virtual drone past the take-off), and this "
            "flight never was; fly it longer (--duration)")
    with np.load(summary_path.with_suffix(".slave.truth.npz")) as z:
        tt, xr = z["t_ns"], z["xi_r"]
    d = summary.get("link_delay") or {}
    off = None
    if d.get("offset_ms") is not None:  # θ(t) = offset + skew (t − now)
        off = SimpleNamespace(offset_ns=d["offset_ms"] * 1e6, skew=(d.get("skew_ppm") or 0.0)
                              * 1e-6, at_ns=d["now_ns"])
    tt = truth_in_master_clock(tt, off)
    t0 = t[0]
    return {"t": (t - t0) / 1e9, "pred": pred, "delayed": delayed,
            "truth_t": (tt - t0) / 1e9, "truth": vector_r_to_v(xr), "summary": summary}


def plot(data: dict, out: Path, window_s: tuple[float, float] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = data["summary"]
    t, tt = data["t"], data["truth_t"]
    keep = (tt >= t[0] - 0.5) & (tt <= t[-1] + 0.5)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, k, name in ((axes[0], 0, "x_v"), (axes[1], 2, "z_v")):
        ax.plot(tt[keep], data["truth"][keep, k], color="black", lw=2.2, label="true (slave)")
        ax.plot(t, data["delayed"][:, k], color="#ff8000", lw=1.5,
                label="phantom (latest report)")
        ax.plot(t, data["pred"][:, k], color="#783ceb", lw=1.5, ls="--",
                label="predicted phantom")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(alpha=0.3)
        if window_s is not None:
            ax.set_xlim(*window_s)
    axes[1].set_xlabel("t (s, master clock, from the start of the counted flight)")
    axes[0].legend(loc="upper left", fontsize=9)
    def num(key: str, fmt: str) -> str:
        v = s.get(key)
        return "—" if v is None else format(v, fmt)

    axes[0].set_title(
        f"Real drone position; one-way delay up {num('one_way_ms_up_p50', '.1f')} ms, down "
        f"{num('one_way_ms_down_p50', '.1f')} ms. RMS vs true: delayed phantom "
        f"{num('delayed_phantom_rms_m', '.3f')} m, predicted "
        f"{num('predicted_phantom_rms_m', '.4f')} m", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.plots.delay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("summary", help="the master's --summary FILE of a --spawn-slave flight")
    ap.add_argument("--out", default="figures/predictive_display.png")
    ap.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"),
                    help="show only this time window (s)")
    args = ap.parse_args(argv)
    p = Path(args.summary)
    for need in (p, p.with_suffix(".phantoms.npz"), p.with_suffix(".slave.truth.npz")):
        if not need.exists():
            print(f"delay_plot: {need} is missing; fly with --spawn-slave --summary {p}",
                  file=sys.stderr)
            return 2
    try:
        data = load(p)
    except NoCountedFlightError as exc:
        print(f"delay_plot: {exc}", file=sys.stderr)
        return 1
    out = plot(data, Path(args.out), tuple(args.window) if args.window else None)
    print(f"delay_plot: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
