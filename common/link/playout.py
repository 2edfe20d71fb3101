"""Playout (de-jitter) buffer: apply each datagram at its send time + H (design §9).

A receiver that uses each datagram when it arrives turns the network's variable delay
into a variable delay of the plant, and its reordering into lost references (the
replay window keeps only the newest, :mod:`common.link.sequence`). The playout buffer
holds every datagram until ``t_send + H`` in the receiver's clock — the send stamp
mapped with the clock offset of :mod:`common.link.clock` — and releases them in
sequence order. The plant then sees one constant, known delay H, the assumption under
every chapter-4 predictor, and a datagram overtaken in the network is still used as
long as it arrives before its playout time.

* **H fixed** (``[link] playout_ms`` > 0) or **adaptive** (``playout_ms = 0``): the
  ``playout_percentile`` (99th) of the one-way delays measured over the last
  ``playout_window_s`` (5 s), plus a margin of ``playout_margin_ms`` (5 ms) and
  ``playout_margin_spread`` (0.1) × (p99 − p50), so a heavy tail gets more room, reached
  by slewing — up at
  ``playout_slew_up_ms_per_s``, down at ``playout_slew_down_ms_per_s`` or, far above
  the target, with time constant ``playout_shrink_tau_s`` on the excess — the way VoIP
  jitter buffers (WebRTC NetEq) and game-netcode interpolation buffers grow quickly
  and shrink slowly. While H grows at rate r the released stream plays 1/(1 + r) slow
  (10 % at the default 100 ms/s), so growth is quick but not instant. Buffering starts
  near the delay the stream already has and grows from there, so switching the buffer on
  never leaves a long gap in the released stream (a gap the slave's link-loss failsafe would
  take for silence): it starts at the current delay plus at most ``playout_max_jump_ms``
  (200 ms, a pause of the released stream well below the slave's 0.5 s link-loss hold).
* **Late datagrams**: one that arrives after its playout time is used only if it is
  newer than everything already released (so the plant never steps back in time); it
  is counted as *late* either way, and as *stale* when it is dropped.
* **The timeline beside it** (``[link] playout = "timeline"``, the default,
  :mod:`common.link.timeline`):
  the slave's position reference comes from the references' own trajectory, played at
  t_now − H with H for the error; this buffer, as under ``"auto"``, still orders what
  the rest of the slave uses (commands, the ground loop's F_u, which wants a constant
  delay); the failsafe timer runs from the newest arrival. A master (the way down) with
  ``"timeline"`` holds no report.
* **When it is on** (``[link] playout``): ``"on"``, ``"off"``, or ``"auto"`` (and so under
  ``"timeline"``):
  off on a clean link — no delay is added to what arrives in order — and on as soon as
  the measured jitter exceeds ``playout_auto_jitter_ms`` (5 ms); off again when it has
  stayed below half of that for ``playout_auto_off_s`` (10 s). The jitter is the spread
  p90 − p50 of the one-way delay within each second of the window, the median over the
  seconds (:func:`jitter_spread_ns`): a loopback link spreads by tens of µs, ``delay 40ms
  10ms`` by 8 ms, ``delay 100ms 20ms`` by 16 ms. The 90th percentile and the median over
  seconds, because a receiver that is itself descheduled for a moment (a CPU stall, a
  browser starting on the same cores) finds a burst of datagrams waiting whose "delays"
  fill the top of one second; a buffer cannot help with that, so it must not switch on.

The buffer is pure (times are passed in, ns); :class:`common.link.endpoint.LinkEndpoint`
feeds it. Without a known clock offset (before the first echo in ``estimate`` mode) a
datagram's send time is unknown and it is released at once.
"""

from __future__ import annotations

import heapq
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, Literal, TypeVar

from common.config.schema import derived, param, read_config

if TYPE_CHECKING:
    from common.config import Section

PlayoutMode = Literal["auto", "on", "off", "timeline"]
PLAYOUT_MODES: tuple[PlayoutMode, ...] = ("auto", "on", "off", "timeline")
T = TypeVar("T")
log = logging.getLogger(__name__)
_MS = 1_000_000
_EVAL_EVERY_NS = 100 * _MS  # recompute the percentile target 10 times a second


@dataclass(frozen=True)
class PlayoutConfig:
    """The playout keys of ``[link]``."""

    mode: PlayoutMode = param("timeline", key="playout", choices=PLAYOUT_MODES)
    fixed_ms: float = param(0.0, key="playout_ms", ge=0, le=10_000,
                            doc="> 0 fixed H, 0 adaptive")
    percentile: float = param(99.0, key="playout_percentile", gt=0, le=100)
    margin_ms: float = param(5.0, key="playout_margin_ms", ge=0, le=10_000)
    margin_spread: float = param(0.1, key="playout_margin_spread", ge=0, le=10,
                                 doc="+ this × (p99 − p50): more margin for a wider tail")
    window_s: float = param(5.0, key="playout_window_s", gt=0, le=600)
    slew_up_ms_per_s: float = param(100.0, key="playout_slew_up_ms_per_s", gt=0)
    slew_down_ms_per_s: float = param(10.0, key="playout_slew_down_ms_per_s", gt=0)
    shrink_tau_s: float = param(5.0, key="playout_shrink_tau_s", gt=0)
    max_jump_ms: float = param(200.0, key="playout_max_jump_ms", ge=0, le=450)
    auto_jitter_ms: float = param(5.0, key="playout_auto_jitter_ms", gt=0)
    auto_off_s: float = param(10.0, key="playout_auto_off_s", ge=0)
    max_ms: float = param(2000.0, key="playout_max_ms", gt=0, le=60_000)
    min_samples: int = derived(20)
    max_items: int = derived(4096)

    @classmethod
    def from_section(cls, sec: Section) -> PlayoutConfig:
        return read_config(cls, sec)


def playout_target_ns(one_way_ns: list[int], percentile: float, margin_ns: float) -> float:
    """Adaptive H: the ``percentile`` of the one-way delays plus the margin (ns)."""
    s = sorted(one_way_ns)
    k = min(len(s) - 1, max(0, math.ceil(percentile / 100.0 * len(s)) - 1))
    return float(s[k]) + margin_ns


def _p90_minus_p50(xs: list[int]) -> float:
    s = sorted(xs)
    return float(s[min(len(s) - 1, math.ceil(0.90 * len(s)) - 1)] - s[len(s) // 2])


def jitter_spread_ns(samples: deque[tuple[int, int]] | list[tuple[int, int]], now_ns: int,
                     sub_s: float = 1.0, min_per_sub: int = 10) -> float:
    """The jitter the auto switch looks at: p90 − p50 of the one-way delays within each
    ``sub_s`` of the window, the median over those sub-windows.

    Network jitter shows in every second; a receiver that is itself descheduled for a
    moment finds a burst of datagrams waiting, whose "delays" fill one second of the
    window (a buffer cannot help with that, so it must not switch the buffer on).
    """
    sub = round(sub_s * 1e9)
    bins: dict[int, list[int]] = {}
    for t, d in samples:
        bins.setdefault((now_ns - t) // sub, []).append(d)
    spreads = sorted(_p90_minus_p50(v) for v in bins.values() if len(v) >= min_per_sub)
    if not spreads:
        return _p90_minus_p50([d for _, d in samples])
    n = len(spreads)
    return spreads[n // 2] if n % 2 else 0.5 * (spreads[n // 2 - 1] + spreads[n // 2])


def slew(current: float, target: float, dt_s: float, up_per_s: float,
         down_per_s: float) -> float:
    """Move ``current`` toward ``target`` by at most up/down rate × dt."""
    if target > current:
        return min(target, current + up_per_s * dt_s)
    return max(target, current - down_per_s * dt_s)


def slew_h(h_ns: float, target_ns: float, dt_s: float, cfg: PlayoutConfig) -> float:
    """H moved toward its target over ``dt_s``: up at ``slew_up_ms_per_s``; down at
    ``slew_down_ms_per_s``, or faster far above the target (a start-up transient), with
    time constant ``shrink_tau_s`` on the excess."""
    down = max(cfg.slew_down_ms_per_s * _MS, (h_ns - target_ns) / cfg.shrink_tau_s)
    return slew(h_ns, target_ns, dt_s, cfg.slew_up_ms_per_s * _MS, down)


@dataclass(frozen=True)
class PlayoutCounts:
    offered: int = 0
    late: int = 0          # arrived after their playout time (used or not)
    late_used: int = 0     # late, but newest: released at once
    stale: int = 0         # late and superseded: dropped
    released: int = 0
    flushed: int = 0       # dropped on a new session or overflow
    activations: int = 0

    @property
    def late_fraction(self) -> float:
        return self.late / self.offered if self.offered else 0.0


class PlayoutBuffer(Generic[T]):
    """Hold items until ``sent_ns + H``; release them in sequence order (see module doc).

    ``observe(now, d)`` with every measured one-way delay; ``admit(seq)`` before
    ``offer`` for datagrams that are not the newest; ``release(now)`` returns what is due.
    """

    def __init__(self, cfg: PlayoutConfig | None = None,
                 stamp: Callable[[T, int], T] | None = None) -> None:
        self.cfg = cfg or PlayoutConfig()
        self._stamp = stamp  # applied to a held item when it is released at time t
        c = self.cfg
        self.active = c.mode == "on"
        self.H_ns: float | None = c.fixed_ms * _MS if c.fixed_ms > 0 else None
        self.target_ns: float | None = self.H_ns
        self.spread_ns: float | None = None
        self._window_ns = round(c.window_s * 1e9)
        self._samples: deque[tuple[int, int]] = deque(maxlen=200_000)
        self._heap: list[tuple[int, int, int, T]] = []  # (seq, sent_ns, tiebreak, item)
        self._ready: list[T] = []
        self._n = 0
        self._last_seq = 0           # newest released sequence number
        self._last_sent: int | None = None  # and its send time
        self._last_eval = -1 << 62
        self._last_slew: int | None = None
        self._quiet_since: int | None = None
        self._c = dict.fromkeys(PlayoutCounts.__dataclass_fields__, 0)
        if self.active:
            self._c["activations"] = 1

    # -- delay statistics -----------------------------------------------------------
    def observe(self, now_ns: int, one_way_ns: int) -> None:
        """One measured one-way delay (receiver clock); updates H and the auto switch."""
        self._samples.append((now_ns, one_way_ns))
        if now_ns - self._last_eval >= _EVAL_EVERY_NS:
            self._last_eval = now_ns
            self._evaluate(now_ns)
        self._slew(now_ns)

    def _evaluate(self, now_ns: int) -> None:
        c = self.cfg
        while self._samples and self._samples[0][0] < now_ns - self._window_ns:
            self._samples.popleft()
        if len(self._samples) < c.min_samples:
            return
        d = sorted(s[1] for s in self._samples)
        p50 = d[len(d) // 2]
        self.spread_ns = jitter_spread_ns(self._samples, now_ns)
        if c.fixed_ms <= 0:
            k = min(len(d) - 1, max(0, math.ceil(c.percentile / 100.0 * len(d)) - 1))
            p99 = d[min(len(d) - 1, math.ceil(0.99 * len(d)) - 1)]
            margin = c.margin_ms * _MS + c.margin_spread * (p99 - p50)
            self.target_ns = min(float(d[k]) + margin, c.max_ms * _MS)
        if c.mode in ("auto", "timeline"):
            on = self.spread_ns > c.auto_jitter_ms * _MS
            quiet = self.spread_ns < 0.5 * c.auto_jitter_ms * _MS
            if on and not self.active:
                self._activate(now_ns)
            if self.active:
                if not quiet:
                    self._quiet_since = None
                elif self._quiet_since is None:
                    self._quiet_since = now_ns
                elif now_ns - self._quiet_since >= c.auto_off_s * 1e9:
                    self._deactivate(now_ns)

    def _activate(self, now_ns: int) -> None:
        self.active = True
        self._c["activations"] += 1
        self._quiet_since = None
        if self.cfg.fixed_ms <= 0 and self.target_ns is not None:
            self.H_ns = self._start_value(now_ns, self.target_ns)
        log.info("playout buffer on: jitter (p90 - p50 of the one-way delay) %.1f ms > "
                 "%.1f ms; H = %.1f ms", (self.spread_ns or 0) / _MS, self.cfg.auto_jitter_ms,
                 (self.H_ns or 0) / _MS)

    def _start_value(self, now_ns: int, target: float) -> float:
        """Where H starts when buffering begins: the delay the last released item has
        now plus at most ``max_jump_ms`` (so the released stream pauses no longer than
        that, well below the slave's 0.5 s link-loss hold), at most the target; then it
        slews."""
        if self._last_sent is None:
            return target
        return max(0.0, min(target, float(now_ns - self._last_sent)
                            + self.cfg.max_jump_ms * _MS))

    def _deactivate(self, now_ns: int) -> None:
        log.info("playout buffer off: jitter %.1f ms below %.1f ms for %.0f s",
                 (self.spread_ns or 0) / _MS, 0.5 * self.cfg.auto_jitter_ms, self.cfg.auto_off_s)
        self.active = False
        self._quiet_since = None
        for seq, _, _, item in sorted(self._heap):  # release what waits, in order
            self._release_now(item if self._stamp is None else self._stamp(item, now_ns), seq)
        self._heap.clear()

    def _slew(self, now_ns: int) -> None:
        c = self.cfg
        if c.fixed_ms > 0 or self.target_ns is None:
            self._last_slew = now_ns
            return
        if self.H_ns is None:
            self.H_ns = self._start_value(now_ns, self.target_ns)
            log.info("playout buffer: H = %.1f ms (first estimate)%s", self.H_ns / _MS,
                     "" if self.active else "; off until the jitter exceeds "
                     f"{self.cfg.auto_jitter_ms:g} ms")
        elif self._last_slew is not None:
            self.H_ns = slew_h(self.H_ns, self.target_ns,
                               max(0.0, (now_ns - self._last_slew) / 1e9), c)
        self._last_slew = now_ns

    # -- items ------------------------------------------------------------------------
    @property
    def buffering(self) -> bool:
        """Whether items are held (on, and H known)."""
        return self.active and self.H_ns is not None

    def admit(self, seq: int) -> bool:
        """May a datagram that is not the newest still be used? (buffering, and newer than
        everything released). Count it as offered, late and stale when not."""
        if self.buffering and seq > self._last_seq:
            return True
        if self.buffering:
            self._c["offered"] += 1
            self._c["late"] += 1
            self._c["stale"] += 1
        return False

    def offer(self, item: T, seq: int, sent_ns: int | None, now_ns: int) -> bool:
        """Take an admitted item; True if it is late (its playout time has passed)."""
        self._c["offered"] += 1
        if not self.buffering or sent_ns is None:
            self._release_now(item, seq, sent_ns)
            return False
        assert self.H_ns is not None
        late = sent_ns + self.H_ns <= now_ns
        if late:
            self._c["late"] += 1
            if seq <= self._last_seq:
                self._c["stale"] += 1
                return True
            self._c["late_used"] += 1
        if len(self._heap) >= self.cfg.max_items:
            heapq.heappop(self._heap)
            self._c["flushed"] += 1
        self._n += 1
        heapq.heappush(self._heap, (seq, sent_ns, self._n, item))
        return late

    def _release_now(self, item: T, seq: int, sent_ns: int | None = None) -> None:
        self._ready.append(item)
        self._c["released"] += 1
        self._last_seq = max(self._last_seq, seq)
        if sent_ns is not None:
            self._last_sent = sent_ns

    def release(self, now_ns: int) -> list[T]:
        """Everything due at ``now_ns``, in sequence order."""
        H = self.H_ns if self.H_ns is not None else 0.0
        heap = self._heap
        while heap and heap[0][1] + H <= now_ns:
            seq, sent, _, item = heapq.heappop(heap)
            if seq <= self._last_seq:  # cannot happen with one session; never go back
                self._c["stale"] += 1
                continue
            self._release_now(item if self._stamp is None else self._stamp(item, now_ns), seq,
                              sent)
        out, self._ready = self._ready, []
        return out

    def next_due_ns(self) -> int | None:
        """When the next held item is due (None if nothing is held)."""
        if not self._heap:
            return None
        return math.ceil(self._heap[0][1] + (self.H_ns or 0.0))

    def reset_session(self) -> None:
        """A new peer session: its sequence numbers start again; drop what waits."""
        self._c["flushed"] += len(self._heap)
        self._heap.clear()
        self._last_seq = 0
        self._last_sent = None

    @property
    def held(self) -> int:
        return len(self._heap)

    @property
    def counts(self) -> PlayoutCounts:
        return PlayoutCounts(**self._c)

    def snapshot(self) -> dict[str, object]:
        c = self.counts
        return {
            "mode": self.cfg.mode,
            "active": self.active,
            "H_ms": None if self.H_ns is None or not self.active else self.H_ns / _MS,
            "target_ms": None if self.target_ns is None else self.target_ns / _MS,
            "jitter_spread_ms": None if self.spread_ns is None else self.spread_ns / _MS,
            "held": len(self._heap),
            "offered": c.offered, "late": c.late, "late_used": c.late_used,
            "stale": c.stale, "released": c.released, "flushed": c.flushed,
            "activations": c.activations,
            "late_fraction": c.late_fraction,
        }
