"""A rolling window of samples and its percentiles: the one implementation behind the
link's RTT and one-way delay (:class:`common.link.stats.LinkStats`), the master's loop
periods (``master.session.LoopTiming``), the slave's tick intervals
(``common.timing.PeriodStats``) and the relay's delays and lateness
(``lab.netlab.relay.engine``).

Appending is O(1) into a preallocated numpy ring (:class:`Ring`, 8 bytes a sample); a
percentile copies the window out (~0.1 ms for a few thousand samples), so callers that
report often cache it.
Percentiles are numpy's default (linear interpolation between closest ranks).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class Ring:
    """The last ``size`` numbers of ``dtype`` in one preallocated numpy array.

    8 bytes a sample whatever their count: a ``deque`` of Python numbers costs ~40 (the
    object and its slot), so a window of 60 000 samples filled over ten minutes grew the
    process by ~2.4 MB (docs/soak.md); this one is 480 kB, allocated and resident at once.
    """

    def __init__(self, size: int, dtype: type[np.generic] = np.float64) -> None:
        if size < 1:
            raise ValueError(f"Ring size must be >= 1 sample, got {size}")
        self.size = size
        # written through once (np.full), so its pages are resident from the start: a
        # calloc'ed np.zeros would be faulted in as it fills and grow the RSS for minutes
        self._a = np.full(size, 0, dtype)
        self._n = 0  # samples appended since the last clear

    def append(self, x: float) -> None:
        self._a[self._n % self.size] = x
        self._n += 1

    def clear(self) -> None:
        self._n = 0

    def copy(self) -> Ring:
        r = Ring.__new__(Ring)
        r.size, r._a, r._n = self.size, self._a.copy(), self._n
        return r

    def __len__(self) -> int:
        return min(self._n, self.size)

    def tail(self, k: int) -> np.ndarray:
        """The newest ``k`` samples (fewer if fewer are kept), oldest first (a copy)."""
        k = min(k, len(self))
        if k <= 0:
            return self._a[:0].copy()
        end = self._n % self.size
        start = end - k
        if start >= 0:
            return self._a[start:end].copy()
        return np.concatenate((self._a[start:], self._a[:end]))

    def ordered(self) -> np.ndarray:
        """Every sample kept, oldest first (a copy)."""
        return self.tail(self.size)

    def last(self) -> float | int:
        """The newest sample as a Python number (IndexError while empty)."""
        if not self._n:
            raise IndexError("Ring is empty")
        out: float | int = self._a[(self._n - 1) % self.size].item()
        return out


class RollingWindow:
    """The last ``size`` samples of one quantity (older ones drop out), 8 bytes each
    (:class:`Ring`)."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"RollingWindow size must be >= 1 sample, got {size}")
        self.size = size
        self._d = Ring(size)

    def append(self, x: float) -> None:
        self._d.append(x)

    def copy(self) -> RollingWindow:
        """A copy of the window (cheap: take it under a lock, compute outside)."""
        w = RollingWindow.__new__(RollingWindow)
        w.size, w._d = self.size, self._d.copy()
        return w

    def clear(self) -> None:
        self._d.clear()

    def __len__(self) -> int:
        return len(self._d)

    def __bool__(self) -> bool:
        return len(self._d) > 0

    def __iter__(self) -> Iterator[float]:
        return iter(self._d.ordered().tolist())

    @property
    def last(self) -> float | None:
        """The newest sample (None while empty)."""
        return float(self._d.last()) if len(self._d) else None

    def sum(self) -> float:
        """Sum of the samples in the window, oldest first (0.0 while empty)."""
        return float(sum(self._d.ordered().tolist()))

    def values(self) -> Array:
        """The samples, oldest first, as a float array (a copy)."""
        return self._d.ordered()

    def percentiles(self, ps: Sequence[float], *,
                    of: Callable[[Array], Array] | None = None) -> list[float] | None:
        """The ``ps`` percentiles (0–100) of the window, or of ``of(samples)`` (e.g. a
        unit change or |period − target|); None while the window is empty."""
        if not self._d:
            return None
        v = self.values()
        return [float(x) for x in np.percentile(v if of is None else of(v), ps)]

    def percentile(self, p: float, *, of: Callable[[Array], Array] | None = None
                   ) -> float | None:
        """One percentile (0–100), as :meth:`percentiles`; None while empty."""
        out = self.percentiles([p], of=of)
        return None if out is None else out[0]


class RunningRms:
    """Count, RMS and max of an error's norm over a whole run (constant memory)."""

    def __init__(self) -> None:
        self.n = 0
        self.sum_sq = 0.0
        self.max = 0.0

    def add(self, norm: float, norm_sq: float | None = None) -> None:
        """One sample ‖e‖ (``norm_sq`` = ‖e‖² when the caller has it exactly)."""
        self.n += 1
        self.sum_sq += norm * norm if norm_sq is None else norm_sq
        self.max = max(self.max, norm)

    @property
    def rms(self) -> float | None:
        """sqrt(mean ‖e‖²), or None before the first sample."""
        return math.sqrt(self.sum_sq / self.n) if self.n else None
