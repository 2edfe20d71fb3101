"""``--status FILE``: the running master's numbers, one JSON line every ``--status-every`` s.

The summary (``--summary``) is written once, at the end; a long run (``python -m
lab.soak``) needs the same numbers while it flies, to see whether they drift. Every
``every_s`` seconds of loop time :class:`StatusLog` appends one line to ``FILE`` (opened
once, line-buffered, so a reader sees whole lines) with what happened *since the previous
line*:

* ``master_loop``: ticks and overruns in the interval and the percentiles of the tick
  periods in it (ms), from :class:`master.run.LoopTiming`'s window;
* ``error``: samples, RMS and max of ‖e‖ (m) added to the run's error statistics in the
  interval — the RMS from the change of the running sums, RMS = sqrt(Δ Σ‖e‖² / Δn);
* ``slave``: the latest state report's loop rate, period-error p99 (the slave's rolling
  window) and overrun count (the slave's whole run);
* ``link``: the master endpoint's RTT p50 / p99 (ms, its rolling window), accepted and
  lost counts.

Memory is constant (a few numbers kept between lines); the file grows by one line (about
0.5 kB) per interval.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from common.rounding import rounded

__all__ = ["LoopWindow", "StatusLog", "interval_error"]


@dataclass(frozen=True)
class LoopWindow:
    """The master loop over one interval: ticks, overruns, tick periods (s)."""

    ticks: int
    overruns: int
    periods_s: Sequence[float]

    def as_dict(self) -> dict[str, Any]:
        p = np.asarray(self.periods_s, float) * 1e3
        p50, p99, p100 = (np.percentile(p, [50, 99, 100]).tolist() if p.size
                          else [None, None, None])
        return {"ticks": self.ticks, "overruns": self.overruns,
                "period_ms_p50": rounded(p50, 3), "period_ms_p99": rounded(p99, 3),
                "period_ms_max": rounded(p100, 3)}


def interval_error(n0: int, sum_sq0: float, n1: int, sum_sq1: float) -> float | None:
    """RMS of the samples added between two states (n, Σ‖e‖²) of a running RMS:
    sqrt((Σ₁ − Σ₀)/(n₁ − n₀)); None when none were added."""
    dn = n1 - n0
    return math.sqrt(max(0.0, sum_sq1 - sum_sq0) / dn) if dn > 0 else None


class StatusLog:
    """Appends one status line to ``path`` every ``every_s`` seconds (see the module)."""

    def __init__(self, path: str | Path, every_s: float) -> None:
        if not every_s > 0:
            raise ValueError(f"--status-every must be > 0 s, got {every_s}")
        self.path = Path(path)
        self.every_s = every_s
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] = self.path.open("a", buffering=1)
        self._t_next: float | None = None
        self._t_start: float | None = None
        self._ticks = 0
        self._overruns = 0
        self._err = (0, 0.0)
        self.lines = 0

    def due(self, now_s: float) -> bool:
        """True when a line is due at loop time ``now_s`` (the first call starts the clock)."""
        if self._t_next is None:
            self._t_start, self._t_next = now_s, now_s + self.every_s
            return False
        return now_s >= self._t_next

    def write(self, now_s: float, *, ticks: int, overruns: int,
              recent_periods_s: Sequence[float], err_n: int, err_sum_sq: float,
              err_max: float, slave: dict[str, Any] | None, link: dict[str, Any] | None
              ) -> dict[str, Any]:
        """One line: the interval since the previous one (``recent_periods_s``: the newest
        tick periods, at least the interval's); returns it."""
        assert self._t_start is not None
        dt = ticks - self._ticks
        loop = LoopWindow(dt, overruns - self._overruns,
                          list(recent_periods_s)[-dt:] if dt > 0 else [])
        rms = interval_error(*self._err, err_n, err_sum_sq)
        line = {
            "t_s": rounded(now_s - self._t_start, 3),
            "interval_s": rounded(self.every_s, 3),
            "master_loop": loop.as_dict(),
            "error": {"samples": err_n - self._err[0], "rms_m": rounded(rms, 8),
                      "run_max_m": rounded(err_max, 8)},
            "slave": slave,
            "link": link,
        }
        self._ticks, self._overruns, self._err = ticks, overruns, (err_n, err_sum_sq)
        assert self._t_next is not None
        while self._t_next <= now_s:
            self._t_next += self.every_s
        self._fh.write(json.dumps(line, allow_nan=False) + "\n")
        self.lines += 1
        return line

    def close(self) -> None:
        self._fh.close()
