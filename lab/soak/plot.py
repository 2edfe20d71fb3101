"""The soak's figure: one panel per quantity against the minute of flight (Matplotlib,
Agg backend, as :mod:`lab.plots`): RSS per process, open files, the sizes of the flight
log and the logs, the loop timing of the master and the slave, the tracking error. The
warm-up left out of the verdicts is shaded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

PROCS = ("master", "page", "slave")


def _col(rows: list[dict[str, Any]], *keys: str) -> np.ndarray:
    out = []
    for r in rows:
        v: Any = r
        for k in keys:
            v = None if v is None else v.get(k)
        out.append(np.nan if v is None else float(v))
    return np.asarray(out, float)


def soak_figure(doc: dict[str, Any], path: str | Path) -> Path:
    """Draw the soak of ``doc`` (what :mod:`lab.soak.run` writes) to ``path``."""
    rows = doc["rows"]
    t = _col(rows, "t_min")
    w = float(doc.get("warmup_min", 0.0))
    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    a = ax.ravel()
    v = doc.get("verdicts") or {}
    for p in PROCS:
        g = (v.get("rss") or {}).get(p) or {}
        a[0].plot(t, _col(rows, p, "rss_mb"), label=f"{p} (+{g.get('growth_mb')} MB)")
        a[1].plot(t, _col(rows, p, "fds"), label=p)
    a[0].set_ylabel("RSS (MB)")
    a[1].set_ylabel("open file descriptors")
    a[2].plot(t, _col(rows, "files", "mcap") / 1e6, label="flight log (MCAP)")
    a[2].plot(t, (_col(rows, "slave", "deleted_open_bytes")
                  + _col(rows, "master", "deleted_open_bytes")) / 1e6,
              label="spools (deleted temp files)")
    a[2].set_ylabel("size (MB)")
    for k, lab in (("master_log", "master log"), ("slave_log", "slave log"),
                   ("status", "status lines")):
        a[3].plot(t, _col(rows, "files", k) / 1e3, label=lab)
    a[3].set_ylabel("size (kB)")
    a[4].plot(t, _col(rows, "master_period_ms_p99"), label="master tick period p99 (ms)")
    a[4].plot(t, _col(rows, "slave_period_error_p99_ms") * 10,
              label="slave period error p99 (ms ×10)")
    a[4].plot(t, _col(rows, "loadavg_1m"), ":", label="load average (1 min)")
    a[4].set_ylabel("loop timing")
    a[5].plot(t, _col(rows, "master_overruns"), label="master overruns / sample")
    a[5].plot(t, _col(rows, "slave_overruns"), label="slave overruns / sample")
    a[5].set_ylabel("overruns per sample")
    e = a[5].twinx()
    e.plot(t, _col(rows, "error_rms_m") * 1e6, "k.", ms=3)
    e.set_ylabel("tracking error RMS (µm, dots)")
    for x in a:
        x.axvspan(0, w, color="0.9", zorder=0)
        x.grid(alpha=0.3)
        x.legend(fontsize=7, loc="best")
    for x in ax[-1]:
        x.set_xlabel("flight time (min)")
    verdict = "passed" if v.get("passed") else "FAILED"
    fig.suptitle(f"soak: {doc.get('minutes')} min, pilot {doc.get('pilot')}, relay "
                 f"'{doc.get('impair')}', page open: {doc.get('browser')} — {verdict}",
                 fontsize=10)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
