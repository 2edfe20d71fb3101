"""Clock offset and one-way delay from the stamps already on the wire (design §9).

Every datagram carries its send stamp ``ts``, the echo ``ec`` of the last stamp its
sender accepted from us and how long it held it, ``eh`` (:class:`~common.link.protocol.
Header`). That is the NTP / MAVLink TIMESYNC exchange with no extra message: for a
datagram received at t4 (our clock) that echoes our datagram sent at t1 (our clock),

* t3 = ``ts``, when the peer sent it (peer clock),
* t2 = t3 − ``eh``, when the peer received ours (peer clock),

so the peer's clock minus ours and the round trip are (NTP, RFC 5905 §8)::

    θ = ((t2 − t1) + (t3 − t4)) / 2        offset, peer − local
    δ = (t4 − t1) − (t3 − t2)              round trip on the wire (hold time removed)

With θ each side knows the one-way delay of every datagram *in its own clock*:
received, d_in = t4 − (t3 − θ); sent (from its echo), d_out = (t2 − θ) − t1.

**Asymmetry is unobservable.** θ assumes the two directions take equally long. If the
way out takes d_out and the way back d_in, the estimate is off by (d_out − d_in)/2 and
each one-way delay reads RTT/2 ± asymmetry/2; no exchange of stamps can tell an
asymmetric path from a clock offset. Hence ``[link] clock``:

* ``"estimate"`` (default): stamps are each process's CLOCK_MONOTONIC; θ and its slow
  drift (skew) are estimated here. Exact for symmetric paths, RTT/2 ± asymmetry/2
  otherwise. Right for one host and for two hosts without synchronised clocks.
* ``"shared"``: both processes on one host: CLOCK_MONOTONIC is the same clock for every
  process, θ = 0 and every one-way delay is exact, asymmetric or not.
* ``"synced"``: two hosts whose CLOCK_REALTIME is kept by chrony or PTP: stamps are
  CLOCK_REALTIME and θ = 0 is trusted (the one-way delays are then as good as the
  synchronisation, typically tens of µs with PTP, 0.1–1 ms with chrony over a LAN). A
  step of the realtime clock (an operator setting the date) corrupts the delays
  measured across it.

**The filter** (:class:`ClockEstimator`, ``estimate`` mode). Queueing only ever adds
delay, so the samples with the smallest δ carry the least error (NTP's clock filter,
PX4's RTT gate). Time is cut into bins of ``bin_s`` (1 s, ~100 samples at 100 Hz); each
bin keeps its minimum-δ sample. Over the last ``window_s`` (30 s) of bins a straight
line θ(t) = θ_ref + s·(t − t_ref) is fitted by least squares — s is the skew of the two
oscillators (crystals: tens of ppm), tracked slowly because it is fitted over the whole
window, each bin weighted by 1/(its δ − the smallest δ + 0.25 ms)² since half the
queueing bounds its offset error — then bins whose residual exceeds
``max(4·1.4826·MAD, outlier_floor)`` are dropped and the line refitted; bins whose
best δ exceeds twice the smallest by more
than ``queue_floor_ms`` (a receiver draining a backlog at start-up) are left out. If the
newest ``jump_bins`` bins all sit more than
``jump_ms`` off the line on the same side, the offset has jumped (a peer clock stepped or
a path became asymmetric): the older bins are forgotten, as PX4's timesync resets after
consecutive high-deviation samples. PX4 (``src/lib/timesync``) smooths every sample with
a double exponential filter instead; the windowed minimum plus line fit used here needs
no gain schedule and follows a 100 ppm skew without lag.

Before the first full bin the minimum-δ sample seen so far is the estimate, so the
offset is usable one round trip after contact.

**Test clocks.** ``[link] test_clock_offset_s`` and ``test_clock_skew_ppm`` give a process
an artificial clock, base + offset + skew·(base − start), on the side(s) named by
``test_clock_role``: only for tests of this estimator through real processes (a
deliberately wrong clock on one of two processes on one host). Never set them in flight.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from common.stats import Ring

ClockMode = Literal["estimate", "shared", "synced"]
CLOCK_MODES: tuple[ClockMode, ...] = ("estimate", "shared", "synced")

_NS = 1_000_000_000
_MAD_TO_SIGMA = 1.4826


# -- one exchange ---------------------------------------------------------------------
@dataclass(frozen=True)
class TimesyncSample:
    """The four stamps of one exchange: t1, t4 in the local clock, t2, t3 in the peer's."""

    t1_ns: int
    t2_ns: int
    t3_ns: int
    t4_ns: int

    @property
    def theta_ns(self) -> float:
        """Offset θ = ((t2 − t1) + (t3 − t4))/2: the peer's clock minus ours (ns)."""
        return offset_ns(self.t1_ns, self.t2_ns, self.t3_ns, self.t4_ns)

    @property
    def delta_ns(self) -> int:
        """Round trip δ = (t4 − t1) − (t3 − t2), the peer's hold time removed (ns)."""
        return round_trip_ns(self.t1_ns, self.t2_ns, self.t3_ns, self.t4_ns)


def offset_ns(t1: int, t2: int, t3: int, t4: int) -> float:
    """θ = ((t2 − t1) + (t3 − t4)) / 2, peer minus local (NTP, RFC 5905 §8; design §9)."""
    return ((t2 - t1) + (t3 - t4)) / 2.0


def round_trip_ns(t1: int, t2: int, t3: int, t4: int) -> int:
    """δ = (t4 − t1) − (t3 − t2): time on the wire both ways (design §9)."""
    return (t4 - t1) - (t3 - t2)


# -- clocks -------------------------------------------------------------------------------
class ArtificialClock:
    """``base() + offset + skew·(base() − start)`` in ns: a deliberately wrong clock for tests.

    ``skew_ppm`` = 100 makes it run 100 µs per second fast. The origin ``start_ns`` is the
    base clock when the object is made (reported in summaries so a test can compute the
    true offset at any instant).
    """

    def __init__(self, base: Callable[[], int], offset_s: float = 0.0,
                 skew_ppm: float = 0.0) -> None:
        self.base = base
        self.offset_ns = round(offset_s * _NS)
        self.skew = skew_ppm * 1e-6
        self.start_ns = base()

    def __call__(self) -> int:
        b = self.base()
        return b + self.offset_ns + round(self.skew * (b - self.start_ns))

    def at(self, base_ns: int) -> int:
        """This clock's reading when the base clock reads ``base_ns``."""
        return base_ns + self.offset_ns + round(self.skew * (base_ns - self.start_ns))

    def describe(self) -> dict[str, float | int]:
        return {"offset_s": self.offset_ns / _NS, "skew_ppm": self.skew * 1e6,
                "start_ns": self.start_ns}


def base_clock(mode: ClockMode) -> Callable[[], int]:
    """CLOCK_MONOTONIC for ``estimate`` and ``shared``, CLOCK_REALTIME for ``synced``."""
    if mode not in CLOCK_MODES:
        raise ValueError(f"clock mode must be one of {', '.join(CLOCK_MODES)}, got {mode!r}")
    return time.time_ns if mode == "synced" else time.monotonic_ns


def link_clock(mode: ClockMode, *, test_offset_s: float = 0.0,
               test_skew_ppm: float = 0.0) -> Callable[[], int]:
    """The clock a link endpoint stamps with: :func:`base_clock`, made artificial only when
    a test offset or skew is given."""
    base = base_clock(mode)
    if test_offset_s == 0.0 and test_skew_ppm == 0.0:
        return base
    return ArtificialClock(base, test_offset_s, test_skew_ppm)


def from_monotonic(clock: Callable[[], int]) -> Callable[[int], int] | None:
    """How to read a ``time.monotonic_ns`` instant (a kernel receive stamp) in ``clock``:
    the identity for CLOCK_MONOTONIC, the wall clock's current offset for CLOCK_REALTIME,
    :meth:`ArtificialClock.at` over either; None for any other clock (a test's own), whose
    receive times stay the poll's."""
    if clock is time.monotonic_ns:
        return lambda t: t
    if clock is time.time_ns:
        return lambda t: t + time.time_ns() - time.monotonic_ns()
    if isinstance(clock, ArtificialClock):
        inner = from_monotonic(clock.base)
        if inner is not None:
            return lambda t: clock.at(inner(t))
    return None


# -- the filter ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ClockEstimate:
    """What :class:`ClockEstimator` knows: θ(t) = offset_ns + skew·(t − at_ns)."""

    offset_ns: float
    skew: float
    at_ns: int
    bins: int
    samples: int
    rtt_min_ns: int

    @property
    def skew_ppm(self) -> float:
        return self.skew * 1e6

    def offset_at(self, t_local_ns: int) -> float:
        return self.offset_ns + self.skew * (t_local_ns - self.at_ns)


class ClockEstimator:
    """Peer clock offset θ(t) (peer − local) from :class:`TimesyncSample` s.

    ``mode`` ``shared`` and ``synced`` pin θ = 0 (the samples are still kept, so
    :meth:`measured` shows what the stamps say: the residual asymmetry or
    synchronisation error). See the module docstring for the filter.
    """

    def __init__(self, mode: ClockMode = "estimate", *, window_s: float = 30.0,
                 bin_s: float = 1.0, max_skew_ppm: float = 1000.0,
                 outlier_floor_ms: float = 0.2, jump_ms: float = 50.0,
                 jump_bins: int = 3, max_rtt_s: float = 60.0,
                 queue_floor_ms: float = 2.0) -> None:
        if mode not in CLOCK_MODES:
            raise ValueError(f"clock mode must be one of {', '.join(CLOCK_MODES)}, got {mode!r}")
        if not (bin_s > 0 and window_s >= 2 * bin_s):
            raise ValueError(f"clock filter needs bin_s > 0 and window_s >= 2 bin_s, got "
                             f"bin {bin_s} s, window {window_s} s")
        self.mode: ClockMode = mode
        self.bin_ns = round(bin_s * _NS)
        self.max_bins = max(2, round(window_s / bin_s))
        self.max_skew = max_skew_ppm * 1e-6
        self.outlier_floor_ns = outlier_floor_ms * 1e6
        self.jump_ns = jump_ms * 1e6
        self.jump_bins = jump_bins
        self.max_rtt_ns = round(max_rtt_s * _NS)
        self.queue_floor_ns = round(queue_floor_ms * 1e6)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new peer session)."""
        self._bins: deque[tuple[int, float, int]] = deque(maxlen=self.max_bins)  # (t4, θ, δ)
        self._cur: tuple[int, float, int] | None = None
        self._cur_bin = -1
        self._fit: ClockEstimate | None = None
        self.samples = 0
        self.rejected = 0
        self.resets = 0
        self.last_rtt_ns: int | None = None

    # -- feeding ---------------------------------------------------------------------
    def add(self, s: TimesyncSample) -> bool:
        """Take one exchange; False if it is impossible (negative or huge round trip)."""
        delta = s.delta_ns
        if delta < 0 or delta > self.max_rtt_ns:
            self.rejected += 1
            return False
        self.samples += 1
        self.last_rtt_ns = delta
        point = (s.t4_ns, s.theta_ns, delta)
        b = s.t4_ns // self.bin_ns
        if b != self._cur_bin:
            if self._cur is not None:
                self._bins.append(self._cur)
            self._cur, self._cur_bin = point, b
            self._refit()
        elif self._cur is None or delta < self._cur[2]:
            self._cur = point
            if len(self._bins) < 2:  # the bin being filled is part of the fit
                self._refit()
        return True

    def _points(self) -> list[tuple[int, float, int]]:
        pts = list(self._bins)
        if self._cur is not None and len(pts) < 2:
            pts.append(self._cur)  # early on: use the bin being filled too
        return pts

    def _refit(self) -> None:
        pts = self._points()
        if not pts:
            self._fit = None
            return
        rtt_min = min(p[2] for p in pts)
        t_ref = pts[-1][0]
        # bins whose best sample still queued a lot (a receiver draining a backlog at
        # start-up, a congested second) say little about the offset: leave them out
        quiet = [p for p in pts if p[2] <= 2 * rtt_min + self.queue_floor_ns]
        if quiet and len(quiet) < len(pts):
            pts = quiet
        fit = _line_fit(pts, t_ref, self.max_skew)
        if len(pts) >= 4:
            res = [p[1] - (fit[0] + fit[1] * (p[0] - t_ref)) for p in pts]
            # jump: the newest bins all far off the line, on one side
            k = self.jump_bins
            tail = res[-k:]
            if len(pts) > k and (all(r > self.jump_ns for r in tail)
                                 or all(r < -self.jump_ns for r in tail)):
                self.resets += 1
                for _ in range(len(self._bins) - k):
                    self._bins.popleft()
                pts = pts[-k:]
                fit = _line_fit(pts, t_ref, self.max_skew)
            else:
                mad = _median([abs(r - _median(res)) for r in res])
                limit = max(4.0 * _MAD_TO_SIGMA * mad, self.outlier_floor_ns)
                keep = [p for p, r in zip(pts, res, strict=True) if abs(r) <= limit]
                if 2 <= len(keep) < len(pts):
                    fit = _line_fit(keep, t_ref, self.max_skew)
        self._fit = ClockEstimate(fit[0], fit[1], t_ref, len(pts), self.samples, rtt_min)

    # -- reading -------------------------------------------------------------------------
    @property
    def settled(self) -> bool:
        """θ rests on a whole bin and at least 50 samples (always in ``shared`` /
        ``synced``): the one-way delays are trustworthy from here on."""
        return self.mode != "estimate" or (len(self._bins) >= 1 and self.samples >= 50)

    @property
    def known(self) -> bool:
        """Whether θ is known (always in ``shared`` / ``synced``)."""
        return self.mode != "estimate" or self._fit is not None

    def measured(self) -> ClockEstimate | None:
        """What the stamps say, whatever the mode (None before the first sample)."""
        return self._fit

    def estimate(self) -> ClockEstimate | None:
        """The θ(t) in use: the fit in ``estimate`` mode, exactly 0 otherwise."""
        if self.mode != "estimate":
            f = self._fit
            return ClockEstimate(0.0, 0.0, 0 if f is None else f.at_ns, 0 if f is None
                                 else f.bins, self.samples, 0 if f is None else f.rtt_min_ns)
        return self._fit

    def offset_ns(self, t_local_ns: int) -> float | None:
        """θ at local time ``t_local_ns`` (peer − local), None while unknown."""
        if self.mode != "estimate":
            return 0.0
        f = self._fit
        return None if f is None else f.offset_at(t_local_ns)

    def to_local(self, t_peer_ns: int) -> int | None:
        """A peer stamp in the local clock (None while θ is unknown)."""
        if self.mode != "estimate":
            return t_peer_ns
        f = self._fit
        if f is None:
            return None
        guess = t_peer_ns - f.offset_ns
        return round(t_peer_ns - f.offset_at(round(guess)))


def _median(xs: list[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def _line_fit(pts: list[tuple[int, float, int]], t_ref: int,
              max_skew: float) -> tuple[float, float]:
    """Weighted least squares θ = a + s·(t − t_ref) through the points; s clipped to
    ±max_skew.

    A point's offset error is at most half the queueing in its round trip, δ − δ_min
    (NTP's dispersion), so each point weighs 1/(δ − δ_min + 0.25 ms)². One point, or
    points too close in time for a slope: the weighted mean offset, s = 0.
    """
    d0 = min(p[2] for p in pts)
    ws = [1.0 / ((p[2] - d0) / 1e6 + 0.25) ** 2 for p in pts]
    sw = math.fsum(ws)
    xs = [(p[0] - t_ref) / 1e9 for p in pts]  # seconds, for conditioning
    ys = [p[1] for p in pts]
    mx = math.fsum(w * x for w, x in zip(ws, xs, strict=True)) / sw
    my = math.fsum(w * y for w, y in zip(ws, ys, strict=True)) / sw
    sxx = math.fsum(w * (x - mx) ** 2 for w, x in zip(ws, xs, strict=True))
    span = max(xs) - min(xs)
    if len(pts) < 3 or span < 2.0 or sxx <= 0.0:  # under 2 s of spread: no slope
        return my, 0.0
    sxy = math.fsum(w * (x - mx) * (y - my) for w, x, y in zip(ws, xs, ys, strict=True))
    slope_ns_per_s = sxy / sxx
    skew = max(-max_skew, min(max_skew, slope_ns_per_s / 1e9))
    return my - skew * 1e9 * mx, skew


# -- one-way delays ---------------------------------------------------------------------------
class DelayWindow:
    """One-way delays of one direction over time: recent value, windowed percentiles.

    ``add(t_ns, d_ns)`` per datagram; :meth:`recent_ms` is the median over the last
    ``recent_s`` (what the page shows and what follows a delay step), :meth:`percentile_ms`
    is over everything kept (up to ``max_samples``, e.g. 10 min at 100 Hz).
    """

    def __init__(self, recent_s: float = 0.5, max_samples: int = 60_000,
                 refresh_s: float = 1.0) -> None:
        self.recent_ns = round(recent_s * _NS)
        self.refresh_ns = round(refresh_s * _NS)
        # int64 rings, 8 bytes a sample (a deque of ints cost ~40: 2.4 MB a window at
        # 60 000 samples, grown over the first ten minutes of every run)
        self._t = Ring(max_samples, np.int64)
        self._d = Ring(max_samples, np.int64)
        self.count = 0
        self._sorted: np.ndarray | None = None
        self._sorted_at = -(1 << 62)

    def add(self, t_ns: int, d_ns: int) -> None:
        self._t.append(t_ns)
        self._d.append(d_ns)
        self.count += 1

    def __len__(self) -> int:
        return len(self._d)

    def last_ms(self) -> float | None:
        return self._d.last() / 1e6 if len(self._d) else None

    def recent_ms(self, now_ns: int | None = None) -> float | None:
        """Median of the samples of the last ``recent_s`` (None if none): the newest ones,
        back to the first older than that."""
        if not len(self._d):
            return None
        end = self._t.last() if now_ns is None else now_ns
        k = 64
        while True:  # the newest k samples, more until one is older than the cut
            ts = self._t.tail(k)
            old = np.flatnonzero(ts < end - self.recent_ns)
            if old.size or k >= len(self._t):
                break
            k *= 4
        first = int(old[-1]) + 1 if old.size else 0
        vals: list[float] = self._d.tail(k)[first:].tolist()
        return _median(vals) / 1e6 if vals else None

    def percentile_ms(self, p: float, *, fresh: bool = False) -> float | None:
        """Percentile over everything kept; the sorted copy is refreshed at most once per
        ``refresh_s`` of samples (cheap enough for a page at 50 Hz) unless ``fresh``."""
        if not len(self._d):
            return None
        t_last = int(self._t.last())
        if fresh or self._sorted is None or t_last - self._sorted_at >= self.refresh_ns:
            self._sorted = np.sort(self._d.ordered())
            self._sorted_at = t_last
        s = self._sorted
        k = min(len(s) - 1, max(0, math.ceil(p / 100.0 * len(s)) - 1))
        return int(s[k]) / 1e6
