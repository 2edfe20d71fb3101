"""The y axis of the position-error panel (D): a unit and ticks that stay readable.

Left to itself the plot auto-scales to the data, and a near-zero error (e.g. ±0.3 mm on
a clean loopback link, or exactly 0 before take-off) gives ticks such as "-0", "-0",
"-0". :func:`error_axis` chooses instead

* the unit: millimetres while the largest |e| in the window is under 0.1 m, metres
  above (with a little hysteresis, so a peak near 0.1 m does not flicker);
* a minimum range (``MIN_SPAN`` of the unit: ±5 mm, ±0.1 m) around the data;
* "nice" ticks 1-2-5 × 10ⁿ, with labels of just enough decimals for the step, so every
  label differs from its neighbours and none reads "-0".

The page sends the range, the tick positions and the labels to uPlot as fixed values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # viser's uPlot option types (TypedDicts); no import at run time
    from viser import uplot

MM_BELOW_M = 0.1
"""Show millimetres while max |e| < this (m) ..."""
BACK_TO_MM_BELOW_M = 0.08
"""... and go back from metres to millimetres only below this (hysteresis)."""
MIN_SPAN = {"mm": 10.0, "m": 0.2}
"""Smallest span of the axis, in its unit."""
TARGET_TICKS = 5


@dataclass(frozen=True)
class ErrorAxis:
    """Unit, scale factor from metres, range and ticks of the (D) y axis."""

    unit: str
    factor: float
    lo: float
    hi: float
    ticks: tuple[float, ...]
    labels: tuple[str, ...]


def nice_step(raw: float) -> float:
    """The smallest 1, 2 or 5 × 10ⁿ that is ≥ ``raw`` (> 0)."""
    e = math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        step = m * 10.0 ** e
        if step >= raw * (1 - 1e-9):
            return step
    return 10.0 ** (e + 1)  # pragma: no cover - the loop always returns


def tick_labels(ticks: ArrayLike, step: float) -> tuple[str, ...]:
    """Labels with the decimals the step needs (0.5 → one, 2 → none); never "-0"."""
    d = max(0, -math.floor(math.log10(step) + 1e-9))
    out = []
    for v in np.asarray(ticks, dtype=float):
        s = f"{v:.{d}f}"
        if float(s) == 0.0:
            s = f"{0.0:.{d}f}"
        out.append(s)
    return tuple(out)


def error_axis(e_m: ArrayLike, previous_unit: str | None = None) -> ErrorAxis:
    """The axis for the error samples ``e_m`` (any shape, metres; NaN ignored)."""
    v = np.asarray(e_m, dtype=float).ravel()
    v = v[np.isfinite(v)]
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    if previous_unit == "m":
        unit = "m" if peak >= BACK_TO_MM_BELOW_M else "mm"
    else:
        unit = "mm" if peak < MM_BELOW_M else "m"
    factor = 1e3 if unit == "mm" else 1.0
    lo0, hi0 = (float(v.min()) * factor, float(v.max()) * factor) if v.size else (0.0, 0.0)
    span = MIN_SPAN[unit]
    if hi0 - lo0 < span:
        mid = 0.5 * (lo0 + hi0)
        lo0, hi0 = mid - 0.5 * span, mid + 0.5 * span
    step = nice_step((hi0 - lo0) / (TARGET_TICKS - 1))
    lo = math.floor(lo0 / step + 1e-9) * step
    hi = math.ceil(hi0 / step - 1e-9) * step
    n = round((hi - lo) / step)
    ticks = tuple(float(round(lo + k * step, 12)) for k in range(n + 1))
    return ErrorAxis(unit, factor, float(lo), float(hi), ticks, tick_labels(ticks, step))


def error_scales(ax: ErrorAxis, window_s: float) -> dict[str, uplot.Scale]:
    """uPlot scales of panel (D): the time window on x, the fixed range on y."""
    return {"x": {"time": False, "range": (-window_s, 0.0)},
            "y": {"auto": False, "range": (ax.lo, ax.hi)}}


def error_axes(ax: ErrorAxis) -> tuple[uplot.Axis, uplot.Axis]:
    """uPlot axes of panel (D): the y ticks and their labels given, not computed."""
    return ({"label": "t − now (s)"},
            {"label": ax.unit, "splits": ax.ticks, "values": ax.labels})
