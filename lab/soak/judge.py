"""The soak's verdicts, from the per-minute samples: pure functions, no I/O.

Three criteria (docs/soak.md), each on the samples taken after the warm-up
(``warmup_min``, 5 min: imports, JIT compilation, the first allocations of every buffer
and the allocator's arenas settle there):

* **memory** — :func:`rss_growth`: growth = median of the last ``k`` samples − median
  of the first ``k`` after the warm-up (medians of ``k = 3`` so that one sample caught
  in the middle of a transient — a burst of page traffic, a garbage collection — moves
  neither end); the process passes when growth ≤ ``limit_mb`` (10 MB). The Theil–Sen
  slope (median of the pairwise slopes, robust to outliers) is reported in MB/h beside it.
* **loop timing** — :func:`no_growth`: the samples after the warm-up in three equal
  parts; the percentile series passes when median(last third) ≤ median(second third) ×
  (1 + ``rel_tol``) + ``abs_tol``. The second third, not the first, is the reference, so
  that whatever still settles early in the run is not read as a later improvement, and a
  slow drift shows as the last third above the second. Medians (of ~18 samples each in
  an hour), a tolerance of ``rel_tol`` = 0.3 and an absolute floor per quantity (a p99
  of the master's 10 ms period: 1 ms; of the slave's period error: 0.1 ms; overruns: 5 a
  minute), because on a shared two-core machine a p99 over one minute moves by tens of
  per cent with the neighbours' load, and a count that is 0 has no relative scale. A
  drift that matters (a buffer that makes each tick slower as it fills) grows without
  bound and leaves any fixed tolerance behind within the hour.
* **log size** — :func:`linear_growth`: a least-squares line through (minute, bytes);
  the growth is linear when the line explains the samples (R² ≥ ``r2_min`` = 0.99) and
  the rate of the last third is within ``rate_tol`` (±20 %) of the second third's. A
  file that does not grow (< ``flat_bytes`` over the run) passes as linear at rate 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Sample times (min) and values: lists (None where nothing was measured) or arrays.
Times = Sequence[float] | NDArray[np.float64]
Values = Sequence[float | None] | Sequence[float] | NDArray[np.float64]

__all__ = ["Growth", "Linear", "Trend", "after_warmup", "linear_growth", "no_growth",
           "rss_growth", "theil_sen_slope"]


def after_warmup(t_min: Times, values: Values,
                 warmup_min: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples at t ≥ ``warmup_min`` whose value is known (None dropped)."""
    pts = [(float(t), float(v)) for t, v in zip(t_min, values, strict=True)
           if v is not None and math.isfinite(float(v)) and float(t) >= warmup_min]
    if not pts:
        return np.zeros(0), np.zeros(0)
    a = np.asarray(pts)
    return a[:, 0], a[:, 1]


def theil_sen_slope(t: ArrayLike, v: ArrayLike) -> float | None:
    """The median of the slopes (v_j − v_i)/(t_j − t_i) over all pairs i < j with
    t_j > t_i (Theil–Sen); None with fewer than two distinct times."""
    ta, va = np.asarray(t, float), np.asarray(v, float)
    i, j = np.triu_indices(len(ta), k=1)
    dt = ta[j] - ta[i]
    ok = dt > 0
    if not ok.any():
        return None
    return float(np.median((va[j] - va[i])[ok] / dt[ok]))


@dataclass(frozen=True)
class Growth:
    """One process's RSS after the warm-up (MB)."""

    start_mb: float | None
    end_mb: float | None
    growth_mb: float | None
    max_above_start_mb: float | None
    slope_mb_per_h: float | None
    limit_mb: float
    samples: int
    missing: int  # samples after the warm-up without the process (it had gone)
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def rss_growth(t_min: Times, rss_mb: Values, *,
               warmup_min: float = 5.0, limit_mb: float = 10.0, k: int = 3) -> Growth:
    """RSS growth after the warm-up: median(last ``k``) − median(first ``k``) ≤
    ``limit_mb``. Fewer than 2·``k`` samples after the warm-up fail (nothing judged), and
    so does a process that had gone at any sample after it."""
    t, v = after_warmup(t_min, rss_mb, warmup_min)
    missing = sum(1 for tt, x in zip(t_min, rss_mb, strict=True)
                  if tt >= warmup_min and x is None)
    if len(v) < 2 * k:
        return Growth(None, None, None, None, None, limit_mb, len(v), missing, False)
    start, end = float(np.median(v[:k])), float(np.median(v[-k:]))
    slope = theil_sen_slope(t, v)
    return Growth(round(start, 2), round(end, 2), round(end - start, 2),
                  round(float(v.max()) - start, 2),
                  None if slope is None else round(60.0 * slope, 2), limit_mb, len(v),
                  missing, missing == 0 and end - start <= limit_mb)


@dataclass(frozen=True)
class Trend:
    """A percentile series after the warm-up: the medians of its second and last thirds."""

    second_third: float | None
    last_third: float | None
    bound: float | None
    rel_tol: float
    abs_tol: float
    samples: int
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def no_growth(t_min: Times, values: Values, *,
              warmup_min: float = 5.0, rel_tol: float = 0.3, abs_tol: float = 0.0,
              min_samples: int = 6) -> Trend:
    """median(last third) ≤ median(second third)·(1 + ``rel_tol``) + ``abs_tol`` over
    the samples after the warm-up; fewer than ``min_samples`` fail (nothing judged)."""
    _, v = after_warmup(t_min, values, warmup_min)
    n = len(v)
    if n < max(3, min_samples):
        return Trend(None, None, None, rel_tol, abs_tol, n, False)
    second = float(np.median(v[n // 3: 2 * n // 3]))
    last = float(np.median(v[2 * n // 3:]))
    bound = second * (1.0 + rel_tol) + abs_tol
    return Trend(round(second, 4), round(last, 4), round(bound, 4), rel_tol, abs_tol, n,
                 last <= bound)


@dataclass(frozen=True)
class Linear:
    """A file's size after the warm-up: its least-squares rate and how linear it is."""

    rate_bytes_per_min: float | None
    r2: float | None
    rate_second_third: float | None
    rate_last_third: float | None
    final_bytes: float | None
    samples: int
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _fit(t: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Slope and R² of the least-squares line through (t, v)."""
    slope, icpt = np.polyfit(t, v, 1)
    resid = v - (slope * t + icpt)
    ss_tot = float(((v - v.mean()) ** 2).sum())
    r2 = 1.0 - float((resid ** 2).sum()) / ss_tot if ss_tot > 0 else 1.0
    return float(slope), r2


def linear_growth(t_min: Times, size_bytes: Values, *,
                  warmup_min: float = 5.0, r2_min: float = 0.99, rate_tol: float = 0.2,
                  flat_bytes: float = 1024.0, min_samples: int = 6) -> Linear:
    """Linear growth of a file's size after the warm-up (see the module)."""
    t, v = after_warmup(t_min, size_bytes, warmup_min)
    n = len(v)
    if n < max(6, min_samples):
        return Linear(None, None, None, None, None if not n else float(v[-1]), n, False)
    if float(v.max() - v.min()) < flat_bytes:
        return Linear(0.0, None, 0.0, 0.0, float(v[-1]), n, True)
    rate, r2 = _fit(t, v)
    a, b = n // 3, 2 * n // 3
    r_second, _ = _fit(t[a:b], v[a:b])
    r_last, _ = _fit(t[b:], v[b:])
    ok = r2 >= r2_min and abs(r_last - r_second) <= rate_tol * abs(r_second) \
        and r_second > 0
    return Linear(round(rate, 1), round(r2, 6), round(r_second, 1), round(r_last, 1),
                  float(v[-1]), n, ok)
