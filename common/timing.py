"""Fixed-rate loop with absolute deadlines, and its statistics: the one loop of both sites
(the slave's 500 Hz control loop, the master's 100 Hz reference loop).

Absolute-deadline scheduling: the k-th tick is due at t0 + k·T, whatever the previous
tick cost, so errors do not accumulate (a relative ``sleep(T)`` would drift by the work
time every period). Each wait sleeps with ``time.sleep`` until ``spin_s`` before the
deadline and busy-waits the rest (the OS wakes a sleeper up to some 50–100 µs late;
a short spin absorbs that at a known CPU cost; ``spin_s = 0`` sleeps only).

* An *overrun* is a tick whose deadline had already passed when the previous work
  ended (the loop runs late). The loop then runs the next tick at once, without
  sleeping, to catch up.
* A *resync*: when the loop is more than ``resync_after_periods`` behind (e.g. the
  process was stopped), the schedule restarts from now instead of firing a burst of
  catch-up ticks.
* The *period error* of a tick is |actual interval since the previous tick − T|;
  :class:`PeriodStats` keeps a rolling window (p50/p99 in the state reports) and a
  whole-run histogram (p50/p99 in the summary), plus totals for the mean rate.

``--realtime`` asks the kernel for SCHED_FIFO (:func:`common.realtime.request_realtime`); the loop
works the same without it, only with more jitter.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common.stats import RollingWindow

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopStats:
    """A snapshot of the loop's timing (JSON-ready through :meth:`as_dict`)."""

    ticks: int
    elapsed_s: float
    loop_hz: float            # ticks per second over the whole run
    loop_hz_recent: float     # over the rolling window
    period_error_p50_ms: float
    period_error_p99_ms: float
    period_error_max_ms: float
    overruns: int
    resyncs: int
    busy_fraction: float      # work time / wall time over the rolling window

    def as_dict(self) -> dict[str, float | int]:
        return {
            "ticks": self.ticks,
            "elapsed_s": round(self.elapsed_s, 6),
            "loop_hz": round(self.loop_hz, 3),
            "loop_hz_recent": round(self.loop_hz_recent, 3),
            "period_error_p50_ms": round(self.period_error_p50_ms, 4),
            "period_error_p99_ms": round(self.period_error_p99_ms, 4),
            "period_error_max_ms": round(self.period_error_max_ms, 4),
            "overruns": self.overruns,
            "resyncs": self.resyncs,
            "busy_fraction": round(self.busy_fraction, 4),
        }


class PeriodStats:
    """Tick intervals and work times: a rolling window and a whole-run histogram.

    * :meth:`recent` — percentiles over the last ``window`` ticks, recomputed at most
      every ``refresh_ticks`` ticks (a percentile costs ~0.1 ms; the 100 Hz state
      reports use this);
    * :meth:`snapshot` — the whole run: percentiles from a histogram of the period error
      with 1 µs bins (errors ≥ :data:`HIST_MAX_US` µs share the last bin; the maximum is
      kept exactly), the mean rate, overruns and resyncs. The end-of-run summary uses it.
    """

    HIST_MAX_US = 50_000

    def __init__(self, period_s: float, window: int = 2500, refresh_ticks: int = 250) -> None:
        self.period_s = period_s
        self.refresh_ticks = refresh_ticks
        self._cached: LoopStats | None = None
        self._intervals = RollingWindow(window)  # s
        self._busy = RollingWindow(window)  # s
        self._busy_total = 0.0
        self._hist = [0] * (self.HIST_MAX_US + 1)
        self._first: float | None = None
        self._last: float | None = None
        self.ticks = 0
        self.overruns = 0
        self.resyncs = 0
        self.max_error_s = 0.0

    def on_tick(self, t: float) -> None:
        if self._first is None:
            self._first = t
        elif self._last is not None:
            dt = t - self._last
            self._intervals.append(dt)
            err = abs(dt - self.period_s)
            self._hist[min(int(err * 1e6), self.HIST_MAX_US)] += 1
            if err > self.max_error_s:
                self.max_error_s = err
        self._last = t
        self.ticks += 1

    def on_work(self, busy_s: float) -> None:
        self._busy.append(busy_s)
        self._busy_total += busy_s

    def recent(self) -> LoopStats:
        """Window statistics, recomputed only every ``refresh_ticks`` ticks."""
        c = self._cached
        if c is None or self.ticks - c.ticks >= min(self.refresh_ticks, max(c.ticks, 2)):
            c = self._cached = self._stats(whole_run=False)
        return c

    def snapshot(self) -> LoopStats:
        """Whole-run statistics now."""
        return self._stats(whole_run=True)

    def _percentiles_ms(self, whole_run: bool) -> tuple[float, float]:
        if not whole_run:
            p50, p99 = self._intervals.percentiles(
                [50, 99], of=lambda iv: np.abs(iv - self.period_s)) or [0.0, 0.0]
            return p50 * 1e3, p99 * 1e3
        cum = np.cumsum(self._hist)
        n = int(cum[-1])
        # Bin b holds errors in [b, b + 1) µs; report its centre (±0.5 µs).
        p50, p99 = (int(np.searchsorted(cum, q * n)) + 0.5 for q in (0.50, 0.99))
        return p50 / 1e3, p99 / 1e3

    def _stats(self, whole_run: bool) -> LoopStats:
        elapsed = 0.0 if self._first is None or self._last is None else self._last - self._first
        n = len(self._intervals)
        if n:
            span = self._intervals.sum()
            p50, p99 = self._percentiles_ms(whole_run)
            recent = n / span if span > 0 else 0.0
            busy = (self._busy_total / elapsed if whole_run and elapsed > 0
                    else self._busy.sum() / span if span > 0 else 0.0)
        else:
            p50 = p99 = recent = busy = 0.0
        return LoopStats(
            ticks=self.ticks,
            elapsed_s=elapsed,
            loop_hz=(self.ticks - 1) / elapsed if elapsed > 0 else 0.0,
            loop_hz_recent=recent,
            period_error_p50_ms=p50,
            period_error_p99_ms=p99,
            period_error_max_ms=self.max_error_s * 1e3,
            overruns=self.overruns,
            resyncs=self.resyncs,
            busy_fraction=min(busy, 1.0),
        )


class FixedRateLoop:
    """Ticks at ``rate_hz`` on absolute deadlines: ``while running: t = loop.wait(); work(t)``.

    ``clock`` and ``sleep`` are injectable (tests); ``clock`` returns seconds. ``sleep``
    is a public attribute: the slave replaces it by :meth:`slave.site.SlaveSite.idle`
    and the master by a wait that drains its link, so that datagrams are taken as they
    arrive (it must return by the time it is given, like ``time.sleep``).
    """

    def __init__(self, rate_hz: float, *, spin_s: float = 2e-4,
                 resync_after_periods: int = 50,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep,
                 window: int = 2500) -> None:
        if not rate_hz > 0:
            raise ValueError(f"loop rate must be > 0 Hz, got {rate_hz}")
        if spin_s < 0:
            raise ValueError(f"spin time must be >= 0 s, got {spin_s}")
        self.period_s = 1.0 / rate_hz
        self.spin_s = spin_s
        self.resync_after_s = resync_after_periods * self.period_s
        self.stats = PeriodStats(self.period_s, window)
        self._clock = clock
        self.sleep = sleep
        self._deadline: float | None = None
        self._tick_start: float | None = None

    def wait(self) -> float:
        """Block until the next deadline; returns the tick time (clock seconds)."""
        now = self._clock()
        if self._tick_start is not None:
            self.stats.on_work(now - self._tick_start)
        if self._deadline is None:
            self._deadline = now
        else:
            self._deadline += self.period_s
            late = now - self._deadline
            if late > self.resync_after_s:
                self.stats.resyncs += 1
                log.warning("%g Hz loop %.1f ms behind schedule; resynchronising",
                            1.0 / self.period_s, late * 1e3)
                self._deadline = now
            elif late > 0:
                self.stats.overruns += 1
            else:
                remaining = -late
                if remaining > self.spin_s:
                    self.sleep(remaining - self.spin_s)
                while self._clock() < self._deadline:
                    pass
        t = self._clock()
        self.stats.on_tick(t)
        self._tick_start = t
        return t

    @property
    def deadline(self) -> float | None:
        """Deadline of the current tick."""
        return self._deadline
