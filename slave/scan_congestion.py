"""The scans' congestion response: a delay-based scavenger (LEDBAT, RFC 6817; TCP Vegas).

The scans are the one flow of the link that may give way, so they yield to a queue the
slave *sees building* instead of waiting for a refused send (which comes only from the
slave's own socket, and a queue beyond the host never refuses: it drops a state).

**The signal.** Every reference from the master echoes the stamp ``ec`` of the last
state report it received and how long it held it, ``eh`` (PROTOCOL.md §2), so each one
brings the master's arrival time of that state, t2 = ts − eh (master clock), and its send
time t1 = ec (slave clock). Their difference is the one-way delay slave → master plus the
unknown clock offset θ:

    d_raw = (ts − eh) − ec = d_out + θ                                          (1)

θ (and the path's propagation) cancel in the queueing delay, as in LEDBAT §2.4.1:

    q = min_{last filter_ms} d_raw − min_{last base_window_s} d_raw            (2)

the *current* delay as the minimum over the last ``filter_ms`` (40 ms: ~4 states, as
LEDBAT's CURRENT_FILTER; a single chunk's own serialisation at the head of a 60 kB/s
link, 15 ms, drains within it, so ``q`` reads a *standing* queue), and the *base* delay
as the minimum over ``base_window_s`` (10 s, in ten buckets: long enough to see the
queue empty, short enough that a clock skew of 100 ppm moves it by 1 ms and that a path
that became slower is learnt within it). The queue measured is the one in front of the
*states* (the master echoes states only, never scans), which is what must stay short;
the master → slave path does not enter (1).

**The rule** (AIMD on the scans' rate r, bytes/s, starting at the budget):

* **the gate**: no chunk leaves while the *last* sample queues (d_raw − base > T, the
  target (3) below): a chunk's backlog must have drained before the next one;
* **the window**: no chunk leaves while the chunks not yet passed by an echoed state
  (each chunk is in flight until the master echoes a state sent after it: FIFO, so
  the chunk has left the queue) exceed r × (base RTT + ``ECHO_LAG_S``), at least one
  chunk: the samples lag by a round trip, and this bounds what is sent blind;
* **the pace**: a chunk of n bytes makes the next wait n / r;
* ``q > T`` (a standing queue): r ← β r (``decrease``, ½), at most once per
  round trip (only for a sample of a state sent after the last cut: one queue is
  answered once); a datagram the transport refuses is a loss: r ← β r as well;
* ``q < T / 2``: the queue is (nearly) empty: r grows by the budget every
  ``ramp_s`` (4 s) of samples, back up to the budget; between, r holds;
* no samples (no master yet, or it went silent): r holds and nothing is gated;
r never falls below ``MIN_FRACTION`` of the budget.

**The target** T grows with the path's own jitter, so that a path that only jitters is
not taken for a queue:

    T = max(target_ms, noise_factor · σ̂)                                       (3)

*The floor* (``target_ms``, 5 ms) sits between what a drop-tail queue of a few datagrams
holds and the hosts' noise. Above: on a 45 kB/s link a queue of 3 datagrams overflows
when it holds about one state report (8 ms) beyond its usual content, so the queue must
be answered before that. Below: the states' delays move 1-3 ms with the hosts'
scheduling (both loops poll on arrival), and the base drifts under 1 ms with the clock
skew. LEDBAT's 100 ms target is for bulk transfers beside other bulk transfers; here the
flow to protect is a 100 Hz control stream.

*Why it must grow.* With a jitter of standard deviation σ (netem ``delay 50ms 10ms``)
and no queue at all, the base (a minimum over ~1000 samples) lies about 3σ below the
mean delay, the 40 ms minimum (~4 samples) about 1σ below it: q ≈ 2σ, and the last
sample reads 3σ ± σ. With a fixed 5 ms target the gate is shut and the rate cut for
σ ≥ 2-3 ms: scan2d delivered 968 and 726 B/s of 14 042 through 50 ms ± 5 and ± 10 ms.
For the gate to be open for all but a few samples, T must be about 5σ.

*The jitter σ̂ is the path's, not our own queue's.* A queue the chunks build moves the
states' delays too, and a T that grew with it would let the scans loosen their own
brake (measured: RFC 3550 jitter of all samples, × 7, lets the 45 kB/s, 3-datagram link
lose 42 of 600 states). So σ̂ is taken only from (a) *clean* samples: states that no
chunk left before within ``CLEAN_NS`` (30 ms, a 921-byte chunk's serialisation at
30 kB/s), so not the step a chunk puts on the states behind it; (b) their *second*
differences, |d_i − 2 d_{i−1} + d_{i−2}| / 1.954 (for independent normal delays its mean
is √6 · √(2/π) σ = 1.954 σ), so not the slow, near-linear decline of a queue draining at
the link's spare rate (a chunk's backlog at 45 kB/s beside 37 kB/s of states drains for
~100 ms, past any clean window), nor a constant step such as a bottleneck's own
serialisation; (c) one sample per state (the master echoes a state until a newer one
arrives), averaged (running mean over the first 16, then RFC 3550's gain 1/16). On the
narrow links of the tests σ̂ stays 0 (T = 5 ms); through ``delay 50ms 5ms / 10ms /
100ms 20ms / 250ms 50ms`` (normal) it reads 4.9 / 8.4 / 18.6 / 56 ms after 6 s, close to
σ, but its average of 16 moves by a quarter or so: ``noise_factor`` 7 rather than the
5σ the gate needs leaves room for that (5 delivered 87 % of scan2d's rate at 50 ms ± 5).
The cost: on a path that jitters, a queue below T goes unanswered (at σ = 5 ms, 35 ms).
Numbers:
tests/slave/test_scan_sender.py, docs/world.md "Scans go first under congestion".
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Final

from common.config import Section, param, read_config

#: The scans' rate never falls below this fraction of the budget.
MIN_FRACTION: Final = 1.0 / 40.0
#: Buckets of the base window (LEDBAT's BASE_HISTORY).
BASE_BUCKETS: Final = 10
#: What an echo lags behind the chunk it acknowledges beyond the round trip (s): the
#: next state (10 ms), the master's hold until its next reference (up to 10 ms), and 10 ms.
ECHO_LAG_S: Final = 0.05
#: A state is clean (its delay is the path's, not our chunks') when no chunk left within
#: this before it (ns): a 921-byte chunk's serialisation at 30 kB/s.
CLEAN_NS: Final = 30_000_000
#: Mean |second difference| of independent normal delays over their σ: √6 · √(2/π).
SECOND_DIFF_PER_SIGMA: Final = 1.954
#: The noise estimate's gain: a running mean over the first samples, then this (RFC 3550).
NOISE_GAIN_SAMPLES: Final = 16
#: Additive growth is accounted over at most this gap between samples (s).
MAX_GROWTH_STEP_S: Final = 0.1

_NS: Final = 1_000_000_000


@dataclass(frozen=True)
class ScanCongestionConfig:
    """``[sensor]`` congestion keys: the scans' delay-based congestion response."""

    congestion: bool = param(True, onoff=True, doc='"on": scans yield to a queue seen in '
                                                   "the states' one-way delay")
    congestion_target_ms: float = param(5.0, gt=0, le=1000, doc="queueing delay above "
                                        "which no chunk is sent and the scan rate is cut "
                                        "(the floor of the target)")
    congestion_noise_factor: float = param(7.0, ge=0, le=100, doc="the target grows to "
                                           "this many times the path's own jitter")
    congestion_filter_ms: float = param(40.0, gt=0, le=10_000, doc="current delay: the "
                                        "minimum over this")
    congestion_base_window_s: float = param(10.0, gt=0, le=3600, doc="base delay: the "
                                            "minimum over this")
    congestion_decrease: float = param(0.5, gt=0, lt=1, doc="the scan rate's cut factor")
    congestion_ramp_s: float = param(4.0, gt=0, le=3600, doc="an empty queue grows the "
                                     "scan rate by the budget in this many seconds")

    @classmethod
    def from_section(cls, sec: Section) -> ScanCongestionConfig:
        return read_config(cls, sec)


def one_way_raw_ns(echo_stamp_ns: int, stamp_ns: int, echo_hold_ns: int) -> int | None:
    """(1): the peer's arrival time of our echoed datagram (its clock) minus our send
    time of it (ours); None when nothing is echoed (``ec`` = 0)."""
    if echo_stamp_ns <= 0:
        return None
    return (stamp_ns - echo_hold_ns) - echo_stamp_ns


class QueueingDelay:
    """(2): the current minus the base one-way delay, from raw samples of (1)."""

    def __init__(self, filter_s: float, base_window_s: float) -> None:
        self.filter_ns = round(filter_s * _NS)
        self.bucket_ns = max(1, round(base_window_s * _NS / BASE_BUCKETS))
        self._recent: deque[tuple[int, int]] = deque()  # (arrival ns, d_raw)
        self._base: deque[tuple[int, int]] = deque()    # (bucket index, its minimum)
        self.samples = 0

    def add(self, now_ns: int, raw_ns: int) -> None:
        self.samples += 1
        self._recent.append((now_ns, raw_ns))
        while self._recent[0][0] < now_ns - self.filter_ns:
            self._recent.popleft()
        b = now_ns // self.bucket_ns
        if self._base and self._base[-1][0] == b:
            self._base[-1] = (b, min(self._base[-1][1], raw_ns))
        else:
            self._base.append((b, raw_ns))
        while self._base[0][0] <= b - BASE_BUCKETS:
            self._base.popleft()

    def base_ns(self) -> int | None:
        return min(m for _, m in self._base) if self._base else None

    def queueing_ns(self) -> int | None:
        """q of (2), None before the first sample."""
        base = self.base_ns()
        if base is None:
            return None
        return min(d for _, d in self._recent) - base


class ScanRate:
    """The scans' rate r, their window and their gate under the rule of the module
    docstring (AIMD on the standing queue)."""

    def __init__(self, budget_bytes_per_s: float, cfg: ScanCongestionConfig,
                 chunk_bytes: int) -> None:
        self.cfg = cfg
        self.budget_bytes_per_s = budget_bytes_per_s
        self.min_bytes_per_s = MIN_FRACTION * budget_bytes_per_s
        self.rate_bytes_per_s = budget_bytes_per_s
        self.chunk_bytes = chunk_bytes
        self.delay = QueueingDelay(cfg.congestion_filter_ms / 1e3, cfg.congestion_base_window_s)
        self.rtt = QueueingDelay(cfg.congestion_filter_ms / 1e3, cfg.congestion_base_window_s)
        self.target_ns = round(cfg.congestion_target_ms * 1e6)
        self.q_now_ns: int | None = None  # the last sample's queueing delay: the gate
        self.q_ns: int | None = None      # the standing queue (2): the rate
        self.cuts = 0
        self.loss_cuts = 0
        self.q_max_ns = 0
        self.time_queueing_s = 0.0
        self._t_cut_ns: int | None = None  # the local clock at the last cut
        self._t_prev_ns: int | None = None
        self._rate_min_seen = budget_bytes_per_s
        self._last_state_ns = 0   # stamp of the last state sent
        self._echoed_ns = 0       # the newest state stamp the master echoed
        self._flight: deque[tuple[int, int]] = deque()  # (state stamp before it, bytes)
        self.jitter_ns = 0.0  # RFC 3550 jitter of all the raw delays (reported only)
        self._raw_prev: int | None = None
        self.noise_ns = 0.0   # σ̂ of (3): the path's own jitter, from clean samples
        self._noise_n = 0
        self._sample_sent_ns = 0            # the state of the last sample
        self._clean: deque[int] = deque()   # the last clean samples in a row (≤ 3)
        self._chunk_stamps: deque[int] = deque()  # state stamps the chunks followed

    @property
    def target_now_ns(self) -> float:
        """T of (3): the target, grown with the path's own jitter."""
        return max(float(self.target_ns), self.cfg.congestion_noise_factor * self.noise_ns)

    def _is_clean(self, sent_ns: int) -> bool:
        """No chunk left within ``CLEAN_NS`` before the state sent at ``sent_ns``."""
        for c in reversed(self._chunk_stamps):
            if c < sent_ns:
                return c < sent_ns - CLEAN_NS
        return True

    def _add_noise(self, sent_ns: int, raw_ns: int) -> None:
        """σ̂ of (3) from the second differences of consecutive clean samples."""
        if sent_ns == self._sample_sent_ns:
            return  # the same state echoed again: no new sample
        self._sample_sent_ns = sent_ns
        if not self._is_clean(sent_ns):
            self._clean.clear()
            return
        self._clean.append(raw_ns)
        if len(self._clean) > 3:
            self._clean.popleft()
        if len(self._clean) == 3:
            d0, d1, d2 = self._clean
            sigma = abs(d2 - 2 * d1 + d0) / SECOND_DIFF_PER_SIGMA
            self._noise_n += 1
            self.noise_ns += (sigma - self.noise_ns) / min(self._noise_n, NOISE_GAIN_SAMPLES)

    # -- what the slave did -----------------------------------------------------------
    def state_sent(self, stamp_ns: int) -> None:
        """A state report left with this stamp (the link's clock)."""
        self._last_state_ns = stamp_ns

    def chunk_sent(self, nbytes: int) -> None:
        """A chunk left, behind the last state: in flight until a later state is echoed."""
        self._flight.append((self._last_state_ns, nbytes))
        self._chunk_stamps.append(self._last_state_ns)
        while self._chunk_stamps[0] < self._last_state_ns - 2 * CLEAN_NS:
            self._chunk_stamps.popleft()

    def lost(self) -> None:
        """A send the transport refused: cut, as for a queue (guarding the samples of the
        states sent before the last sample arrived)."""
        self._cut(self._t_prev_ns)
        self.loss_cuts += 1

    # -- what came back ---------------------------------------------------------------
    def observe(self, now_ns: int, sent_ns: int, raw_ns: int, rtt_ns: int) -> None:
        """One sample of (1): ``sent_ns`` our send stamp of the echoed state, ``now_ns``
        the arrival of the echo (both the link's clock), ``rtt_ns`` its round trip."""
        self.delay.add(now_ns, raw_ns)
        self.rtt.add(now_ns, rtt_ns)
        if sent_ns > self._echoed_ns:
            self._echoed_ns = sent_ns
            while self._flight and self._flight[0][0] < sent_ns:
                self._flight.popleft()  # ahead of that state in the queue: gone
        base = self.delay.base_ns()
        q = self.delay.queueing_ns()
        assert q is not None and base is not None
        self.q_now_ns, self.q_ns = raw_ns - base, q
        self.q_max_ns = max(self.q_max_ns, self.q_now_ns)
        if self._raw_prev is not None:  # RFC 3550 §6.4.1 jitter of the raw delays
            self.jitter_ns += (abs(raw_ns - self._raw_prev) - self.jitter_ns) / 16.0
        self._raw_prev = raw_ns
        self._add_noise(sent_ns, raw_ns)
        dt_s = 0.0 if self._t_prev_ns is None else min(
            MAX_GROWTH_STEP_S, max(0.0, (now_ns - self._t_prev_ns) / _NS))
        self._t_prev_ns = now_ns
        target = self.target_now_ns
        if q > target:
            self.time_queueing_s += dt_s
            if self._t_cut_ns is None or sent_ns > self._t_cut_ns:
                self._cut(now_ns)
                self.cuts += 1
        elif 2 * q < target:
            self._grow(dt_s)

    def _grow(self, dt_s: float) -> None:
        self.rate_bytes_per_s = min(
            self.budget_bytes_per_s,
            self.rate_bytes_per_s + self.budget_bytes_per_s * dt_s / self.cfg.congestion_ramp_s)

    # -- the decision -----------------------------------------------------------------
    def window_bytes(self) -> float:
        """What may be in flight: r over the base round trip, the echo's own lag (a
        later state, the master's hold) and the target T (a later state's echo is late
        by as much as the delays that are not a queue), at least one chunk."""
        rtt = self.rtt.base_ns()
        lag_s = (0.0 if rtt is None else rtt / _NS) + ECHO_LAG_S + self.target_now_ns / _NS
        return max(float(self.chunk_bytes), self.rate_bytes_per_s * lag_s)

    def in_flight_bytes(self) -> int:
        return sum(n for _, n in self._flight)

    def holds(self, nbytes: int) -> str | None:
        """Why a chunk of ``nbytes`` may not go now ("queueing", "window"), or None."""
        if self.q_now_ns is not None and self.q_now_ns > self.target_now_ns:
            return "queueing"
        if self._flight and self.in_flight_bytes() + nbytes > self.window_bytes():
            return "window"
        return None

    def _cut(self, now_ns: int | None) -> None:
        self.rate_bytes_per_s = max(self.min_bytes_per_s,
                                    self.rate_bytes_per_s * self.cfg.congestion_decrease)
        self._rate_min_seen = min(self._rate_min_seen, self.rate_bytes_per_s)
        self._t_cut_ns = now_ns

    def summary(self) -> dict[str, Any]:
        """JSON-ready: the rule's state and what it did."""
        base, rtt = self.delay.base_ns(), self.rtt.base_ns()
        return {"rate_bytes_per_s": round(self.rate_bytes_per_s),
                "rate_min_bytes_per_s": round(self._rate_min_seen),
                "target_ms": self.cfg.congestion_target_ms,
                "samples": self.delay.samples, "cuts": self.cuts, "loss_cuts": self.loss_cuts,
                "queueing_ms": None if self.q_ns is None else self.q_ns / 1e6,
                "queueing_max_ms": self.q_max_ns / 1e6,
                "time_queueing_s": round(self.time_queueing_s, 3),
                "jitter_ms": round(self.jitter_ns / 1e6, 3),
                "noise_ms": round(self.noise_ns / 1e6, 3),
                "target_now_ms": round(self.target_now_ns / 1e6, 3),
                "base_ms": None if base is None else base / 1e6,
                "rtt_base_ms": None if rtt is None else rtt / 1e6}
