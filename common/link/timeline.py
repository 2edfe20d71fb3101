"""Playout on the reference's own timeline (design §9): interpolate, extrapolate, never wait.

The completeness-first buffer of :mod:`common.link.playout` holds each reference until
its send time + H, with H near the 99th percentile of the one-way delay, so that almost
none is late. For a drone that follows a trajectory that is the wrong trade: every
millisecond of H is paid by every reference, in lag behind the pilot, while a reference
that is a few milliseconds late costs almost nothing if the trajectory is carried on
from the one before it. This module plays the master's virtual trajectory itself:

* **Samples.** Each reference is a point of the virtual trajectory: its time (the
  master's send stamp in this clock, :attr:`common.link.endpoint.Received.sent_local_ns`;
  the master sends a reference in the tick it computes it), position ξ, velocity ξ̇ and
  yaw quaternion q_ψ (already mapped to R by the caller).
* **Play at t_now − H** (:meth:`ReferenceTimeline.play`): between two samples, the cubic
  Hermite interpolant of their positions and velocities (:func:`hermite`, exact on cubic
  trajectories) and the normalised linear interpolation of q_ψ; past the newest sample,
  its constant-velocity extrapolation over at most ``timeline_horizon_ms``
  (:func:`extrapolate`), then its position held there. The played time never goes back,
  so a growing H slows the played trajectory (like the buffer's slewing) and never
  replays it.
* **A late sample still helps** (:meth:`ReferenceTimeline.insert`): one newer than what
  was known corrects the curve from the played instant on. The output's jump that this
  would cause (old curve minus new curve at the played instant, in position and velocity)
  is faded out over the rest of the late sample's interval (at least
  ``timeline_fade_min_ms``) with a smoothstep weight, so there is no step in the
  reference, and the fade's own rate is added to the velocity so the two stay consistent.
* **H for the error** (:func:`timeline_delay_ns`): the H that minimises the expected
  squared error J(H) = (v H)² + E_d[e(d + Δ − H)²] over the measured one-way delays d,
  where v H is the lag every reference pays, Δ the references' interval (to interpolate
  at t the slave needs the first sample after t), and e(τ) what a reference τ late costs:
  ½ a τ² while extrapolating (a constant-velocity extrapolation of a trajectory with
  acceleration a), plus v (τ − E) of lag beyond the horizon E. v and a are the RMS speed
  and acceleration of the recent references, floored (``timeline_speed_floor_m_s``,
  ``timeline_accel_floor_m_s2``) so that a hovering pilot who starts to move, or slams a
  stick, does not find a buffer sized for stillness. H is searched up to the 99th
  percentile of d + Δ, from the larger of two bounds: the ``timeline_min_percentile``
  (50th) of d + Δ (below the median most references would be extrapolated and the slave
  would be predicting, which is the master's reference lead's job, not the playout's),
  and the (1 − ``timeline_max_drop``) quantile of d less Δ, so that about 1.5 % of the
  references come too late to change anything (one more than Δ past its instant finds
  the next one played already). J alone would go lower: the lag a lower H saves is worth
  more than the millimetres the extrapolation costs, and a reference dropped between two
  that arrived costs almost nothing. The bound on drops keeps the stream whole; with the
  master's reference lead on (``--lead on``) the lag of H is led away. H then slews
  toward that target
  with the buffer's rates (:func:`common.link.playout.slew_h`). ``[link] playout_ms`` > 0
  fixes H.

Everything is pure: times are passed in (ns, one clock); arrays are numpy. The slave
(:class:`slave.site.SlaveSite`) feeds it when ``[link] playout = "timeline"``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.config.schema import param, read_config
from common.link.playout import PlayoutConfig, slew_h
from common.maths.quaternion import Array

if TYPE_CHECKING:
    from common.config import Section

_MS = 1_000_000
_EVAL_EVERY_NS = 100 * _MS  # the H target is recomputed 10 times a second
_MIN_SAMPLES = 20           # delays before the first H (the buffer's min_samples)
_MAX_POINTS = 256           # samples kept (2.5 s at 100 Hz: far more than any H)
_MAX_DELAYS = 256           # delays of the window the cost is evaluated on (quantiles)
_MAX_CANDIDATES = 64        # H values tried


@dataclass(frozen=True)
class TimelineConfig:
    """The timeline keys of ``[link]`` (the slew rates, window, fixed H and upper bound
    are the buffer's own, :class:`common.link.playout.PlayoutConfig`)."""

    horizon_ms: float = param(100.0, key="timeline_horizon_ms", ge=0, le=1000,
                              doc="extrapolate at most this far past the newest reference")
    min_percentile: float = param(50.0, key="timeline_min_percentile", ge=0, le=99,
                                  doc="H never below this percentile of the one-way delay "
                                      "plus one interval")
    max_drop: float = param(0.015, key="timeline_max_drop", ge=0, le=0.5,
                            doc="H keeps at most this share of the references too late "
                                "to change anything")
    speed_floor_m_s: float = param(0.5, key="timeline_speed_floor_m_s", ge=0,
                                   doc="v of the cost is at least this")
    accel_floor_m_s2: float = param(2.0, key="timeline_accel_floor_m_s2", ge=0,
                                    doc="a of the cost is at least this")
    fade_min_ms: float = param(20.0, key="timeline_fade_min_ms", gt=0, le=1000,
                               doc="a late sample's correction fades over at least this")

    @classmethod
    def from_section(cls, sec: Section) -> TimelineConfig:
        return read_config(cls, sec)


@dataclass(frozen=True)
class TimelinePoint:
    """One sample of the virtual trajectory: time (ns), ξ, ξ̇ (m, m/s) and q_ψ."""

    t_ns: int
    xi: Array
    xi_dot: Array
    q_psi: Array


@dataclass(frozen=True)
class Played:
    """What the timeline gives at one instant: the reference and how it was made.

    ``kind`` is "interpolated" (between two samples), "extrapolated" (past the newest,
    within the horizon) or "held" (past the horizon: the position stops there).
    ``t_ns`` is the played instant of the trajectory (never decreasing); ``known_ns`` the
    instant of what is known of it: ``t_ns``, or the newest sample's when playing past
    it (the reference's age is measured from there: it grows in an outage)."""

    t_ns: int
    known_ns: int
    xi: Array
    xi_dot: Array
    q_psi: Array
    kind: str


def hermite(p0: TimelinePoint, p1: TimelinePoint, t_ns: int) -> tuple[Array, Array]:
    """Cubic Hermite interpolation of ξ and its derivative between ``p0`` and ``p1``.

    With s = (t − t0)/h, h = t1 − t0: ξ(s) = h00 ξ0 + h h10 ξ̇0 + h01 ξ1 + h h11 ξ̇1, the
    basis h00 = 2s³ − 3s² + 1, h10 = s³ − 2s² + s, h01 = −2s³ + 3s², h11 = s³ − s². It
    matches both ends' positions and velocities, so it is exact on every cubic."""
    h = (p1.t_ns - p0.t_ns) / 1e9
    s = (t_ns - p0.t_ns) / 1e9 / h
    s2, s3 = s * s, s * s * s
    xi = ((2 * s3 - 3 * s2 + 1) * p0.xi + h * (s3 - 2 * s2 + s) * p0.xi_dot
          + (-2 * s3 + 3 * s2) * p1.xi + h * (s3 - s2) * p1.xi_dot)
    xi_dot = ((6 * s2 - 6 * s) * (p0.xi - p1.xi) / h + (3 * s2 - 4 * s + 1) * p0.xi_dot
              + (3 * s2 - 2 * s) * p1.xi_dot)
    return xi, xi_dot


def extrapolate(p: TimelinePoint, t_ns: int, horizon_s: float) -> tuple[Array, Array, bool]:
    """``p`` carried on at constant velocity to ``t_ns``, over at most ``horizon_s``;
    True when the horizon was reached (the position is held there, the velocity is the
    sample's, as a receiver without a buffer tracks its newest reference)."""
    tau = max(0.0, (t_ns - p.t_ns) / 1e9)
    held = tau > horizon_s
    return p.xi + p.xi_dot * min(tau, horizon_s), p.xi_dot, held


def nlerp(q0: Array, q1: Array, s: float) -> Array:
    """Normalised linear interpolation of unit quaternions along the shorter arc (the
    yaw between two references 10 ms apart differs by far less than the few degrees
    where it departs from slerp)."""
    q1s = q1 if float(np.dot(q0, q1)) >= 0.0 else -q1
    q = (1.0 - s) * q0 + s * q1s
    return q / float(np.linalg.norm(q))


def smoothstep(u: float) -> tuple[float, float]:
    """w = 1 − (3u² − 2u³) for u in [0, 1] (1 → 0 with zero slope at both ends), and dw/du."""
    if u >= 1.0:
        return 0.0, 0.0
    if u <= 0.0:
        return 1.0, 0.0
    return 1.0 - (3 * u * u - 2 * u * u * u), -(6 * u - 6 * u * u)


def extrapolation_error_m(tau_s: np.ndarray, speed_m_s: float, accel_m_s2: float,
                          horizon_s: float) -> np.ndarray:
    """e(τ) of a reference τ late: ½ a τ² while extrapolated, plus v (τ − E) of lag past
    the horizon E; 0 when not late (τ ≤ 0)."""
    t = np.maximum(tau_s, 0.0)
    within = np.minimum(t, horizon_s)
    return 0.5 * accel_m_s2 * within * within + speed_m_s * (t - within)


def timeline_delay_ns(one_way_ns: np.ndarray | list[int], speed_m_s: float,
                      accel_m_s2: float, horizon_s: float,
                      min_percentile: float = 50.0, interval_s: float = 0.0,
                      max_drop: float = 0.5) -> float:
    """The H (ns) that minimises J(H) = (v H)² + mean_d e(d + Δ − H)² over the one-way
    delays d (``one_way_ns``), H between a lower bound and the 99th percentile of
    d + Δ (module doc). Δ (``interval_s``) is the references' interval: to interpolate
    at t the slave needs the first sample after t, sent up to Δ later. The lower bound
    is the larger of the ``min_percentile`` of d + Δ (interpolation is the rule,
    extrapolation the exception) and the (1 − ``max_drop``) quantile of d, less Δ (a
    reference more than Δ past its instant finds the next one played already, and
    is dropped)."""
    raw = np.sort(np.asarray(one_way_ns, dtype=float))
    if raw.size > _MAX_DELAYS:  # evenly spaced quantiles keep the distribution's shape
        raw = raw[np.linspace(0, raw.size - 1, _MAX_DELAYS).round().astype(int)]
    gap = interval_s * 1e9
    d = raw + gap
    hi = float(np.percentile(d, 99.0))
    lo = min(hi, max(float(np.percentile(d, min_percentile)),
                     float(np.percentile(raw, 100.0 * (1.0 - max_drop))) - gap))
    if hi <= lo:
        return lo
    cand = np.linspace(lo, hi, _MAX_CANDIDATES)
    tau = (d[None, :] - cand[:, None]) / 1e9
    e = extrapolation_error_m(tau, speed_m_s, accel_m_s2, horizon_s)
    J = (speed_m_s * cand / 1e9) ** 2 + np.mean(e * e, axis=1)
    return float(cand[int(np.argmin(J))])


@dataclass(frozen=True)
class TimelineCounts:
    """What the timeline did: samples inserted, late (their instant already played when
    they arrived), stale (too old to change anything: dropped), and the plays by kind."""

    inserted: int = 0
    late: int = 0
    stale: int = 0
    corrections: int = 0
    interpolated: int = 0
    extrapolated: int = 0
    held: int = 0

    @property
    def played(self) -> int:
        return self.interpolated + self.extrapolated + self.held

    @property
    def late_fraction(self) -> float:
        return self.late / self.inserted if self.inserted else 0.0

    @property
    def extrapolated_fraction(self) -> float:
        """The share of plays past the newest sample (extrapolated or held)."""
        return (self.extrapolated + self.held) / self.played if self.played else 0.0


class ReferenceTimeline:
    """The virtual trajectory from the references that reached the slave, played at
    t_now − H (module doc). ``observe`` every one-way delay, ``insert`` every sample
    (late ones included), ``play`` once per control tick."""

    def __init__(self, cfg: TimelineConfig | None = None,
                 playout: PlayoutConfig | None = None) -> None:
        self.cfg = cfg or TimelineConfig()
        self.playout = playout or PlayoutConfig()
        p = self.playout
        self.H_ns: float | None = p.fixed_ms * _MS if p.fixed_ms > 0 else None
        self.target_ns: float | None = self.H_ns
        self.speed_m_s = 0.0
        self.accel_m_s2 = 0.0
        self.interval_s = 0.0  # the median interval of the samples
        self._delays: deque[tuple[int, int]] = deque(maxlen=20_000)
        self._points: deque[TimelinePoint] = deque(maxlen=_MAX_POINTS)
        self._velocities: deque[tuple[int, Array]] = deque(maxlen=2_000)  # (t, ξ̇)
        self._stamps: deque[int] = deque(maxlen=2_000)  # every sample's t, overtaken too
        self._window_ns = round(p.window_s * 1e9)
        self._last_eval = -1 << 62
        self._last_slew: int | None = None
        self._t_played: int | None = None
        self._last: Played | None = None
        # the fade of a correction: offsets (ξ, ξ̇) at t_start, gone by t_end
        self._fade: tuple[int, int, Array, Array] | None = None
        self._c = dict.fromkeys(TimelineCounts.__dataclass_fields__, 0)

    # -- H ------------------------------------------------------------------------
    def observe(self, now_ns: int, one_way_ns: int) -> None:
        """One measured one-way delay (this clock); re-evaluates and slews H."""
        self._delays.append((now_ns, one_way_ns))
        if now_ns - self._last_eval >= _EVAL_EVERY_NS:
            self._last_eval = now_ns
            self._evaluate(now_ns)
        self._slew(now_ns)

    def _evaluate(self, now_ns: int) -> None:
        while self._delays and self._delays[0][0] < now_ns - self._window_ns:
            self._delays.popleft()
        if self.playout.fixed_ms > 0 or len(self._delays) < _MIN_SAMPLES:
            return
        self._motion(now_ns)
        c = self.cfg
        target = timeline_delay_ns([d for _, d in self._delays],
                                   max(self.speed_m_s, c.speed_floor_m_s),
                                   max(self.accel_m_s2, c.accel_floor_m_s2),
                                   c.horizon_ms / 1e3, c.min_percentile, self.interval_s,
                                   c.max_drop)
        self.target_ns = min(max(target, 0.0), self.playout.max_ms * _MS)

    def _motion(self, now_ns: int) -> None:
        """RMS speed and acceleration of the samples within the window."""
        vs = self._velocities
        start = now_ns - self._window_ns
        while vs and vs[0][0] < start:
            vs.popleft()
        if len(vs) < 2:
            return
        v = np.array([s[1] for s in vs])
        t = np.array([s[0] for s in vs], dtype=float) / 1e9
        self.speed_m_s = float(np.sqrt(np.mean(np.sum(v * v, axis=1))))
        dt = np.diff(t)
        # Δ from every sample's instant, in time order: the newest-so-far ones alone skip
        # those overtaken in the network, and on a reordering link their median interval
        # was twice the sending one (20 ms for 10), which lowered the drop floor by as much
        st = self._stamps
        while st and st[0] < start:
            st.popleft()
        # (every sample in vs is in st too, so st has two here)
        self.interval_s = float(np.median(np.diff(np.sort(np.asarray(st, dtype=float))))) / 1e9
        ok = dt > 1e-4
        if ok.any():
            a = np.diff(v, axis=0)[ok] / dt[ok, None]
            self.accel_m_s2 = float(np.sqrt(np.mean(np.sum(a * a, axis=1))))

    def _slew(self, now_ns: int) -> None:
        p = self.playout
        if p.fixed_ms > 0 or self.target_ns is None:
            self._last_slew = now_ns
            return
        if self.H_ns is None:
            self.H_ns = self.target_ns
        elif self._last_slew is not None:
            self.H_ns = slew_h(self.H_ns, self.target_ns,
                               max(0.0, (now_ns - self._last_slew) / 1e9), p)
        self._last_slew = now_ns

    @property
    def ready(self) -> bool:
        """H known and a sample to play."""
        return self.H_ns is not None and bool(self._points)

    # -- samples ------------------------------------------------------------------
    def insert(self, point: TimelinePoint) -> bool:
        """Add a sample; False if it is stale: no newer than the newest sample at or
        before the played instant, where the curve that is still to play starts, so it
        can change nothing. Any other sample, late ones included, changes the curve from
        the played instant on; the jump that would make is faded out (module doc)."""
        pts = self._points
        tp = self._t_played
        newest = pts[-1].t_ns if pts else None
        late = tp is not None and point.t_ns <= tp
        if late:
            self._c["late"] += 1
        # the newest sample at or before the played instant: the curve from there on
        # starts at it, so an older one changes nothing (play() keeps it first)
        left = pts[0].t_ns if pts and tp is not None and pts[0].t_ns <= tp else None
        if (left is not None and point.t_ns <= left) or any(
                p.t_ns == point.t_ns for p in pts):
            self._c["stale"] += 1
            return False
        self._c["inserted"] += 1
        self._stamps.append(point.t_ns)
        if newest is None or point.t_ns > newest:
            pts.append(point)
            self._velocities.append((point.t_ns, point.xi_dot))
        else:  # overtaken in the network: in time order
            if len(pts) == pts.maxlen:
                pts.popleft()
            i = next(k for k, p in enumerate(pts) if p.t_ns > point.t_ns)
            pts.insert(i, point)
        if tp is not None and self._last is not None:
            self._correct(tp)
        return True

    def _correct(self, tp: int) -> None:
        """Fade out the difference between what was played at ``tp`` and the new curve."""
        assert self._last is not None
        xi, xi_dot, _, _ = self._curve(tp)
        if self._fade is not None:  # a fade under way stays, unless the curve changed
            xi, xi_dot = self._faded(tp, xi, xi_dot)
        d_xi = self._last.xi - xi
        d_v = self._last.xi_dot - xi_dot
        if not (np.any(np.abs(d_xi) > 1e-9) or np.any(np.abs(d_v) > 1e-9)):
            return
        xi, xi_dot, _, _ = self._curve(tp)  # the whole difference fades from here
        d_xi = self._last.xi - xi
        d_v = self._last.xi_dot - xi_dot
        nxt = next((p.t_ns for p in self._points if p.t_ns > tp), None)
        end = max(nxt if nxt is not None else tp, tp + round(self.cfg.fade_min_ms * _MS))
        self._fade = (tp, end, d_xi, d_v)
        self._c["corrections"] += 1

    def _faded(self, t_ns: int, xi: Array, xi_dot: Array) -> tuple[Array, Array]:
        """``xi``, ``xi_dot`` plus what remains of the fade at ``t_ns``."""
        assert self._fade is not None
        t0, t1, d_xi, d_v = self._fade
        w, dw = smoothstep((t_ns - t0) / (t1 - t0))
        if w == 0.0:
            return xi, xi_dot
        return xi + w * d_xi, xi_dot + w * d_v + d_xi * dw / ((t1 - t0) / 1e9)

    def _curve(self, t_ns: int) -> tuple[Array, Array, Array, str]:
        """The raw curve at ``t_ns``: interpolated, extrapolated or held."""
        pts = self._points
        last = pts[-1]
        if t_ns >= last.t_ns:
            if t_ns == last.t_ns:
                return last.xi, last.xi_dot, last.q_psi, "interpolated"
            xi, v, held = extrapolate(last, t_ns, self.cfg.horizon_ms / 1e3)
            return xi, v, last.q_psi, "held" if held else "extrapolated"
        if t_ns <= pts[0].t_ns:
            return pts[0].xi, pts[0].xi_dot, pts[0].q_psi, "interpolated"
        k = len(pts) - 1
        while pts[k - 1].t_ns > t_ns:  # the newest end: the played instant is near it
            k -= 1
        p0, p1 = pts[k - 1], pts[k]
        xi, v = hermite(p0, p1, t_ns)
        s = (t_ns - p0.t_ns) / (p1.t_ns - p0.t_ns)
        return xi, v, nlerp(p0.q_psi, p1.q_psi, s), "interpolated"

    def play(self, now_ns: int) -> Played | None:
        """The reference at ``now_ns − H`` (never before the last played instant); None
        until :attr:`ready`."""
        if not self.ready:
            return None
        assert self.H_ns is not None
        t = now_ns - round(self.H_ns)
        if self._t_played is not None:
            t = max(t, self._t_played)
        xi, xi_dot, q, kind = self._curve(t)
        if self._fade is not None:
            xi, xi_dot = self._faded(t, xi, xi_dot)
            if t >= self._fade[1]:
                self._fade = None
        self._t_played = t
        self._c[kind] += 1
        out = Played(t, min(t, self._points[-1].t_ns), xi, xi_dot, q, kind)
        self._last = out
        while len(self._points) > 2 and self._points[1].t_ns <= t:  # keep one before t
            self._points.popleft()
        return out

    def reset(self) -> None:
        """A new master session: its trajectory starts afresh (H and its delays stay:
        the link is the same)."""
        self._points.clear()
        self._velocities.clear()
        self._stamps.clear()
        self._t_played = None
        self._last = None
        self._fade = None

    # -- reporting ------------------------------------------------------------------
    @property
    def counts(self) -> TimelineCounts:
        return TimelineCounts(**self._c)

    def snapshot(self) -> dict[str, object]:
        c = self.counts
        return {
            "rule": "timeline", "active": self.H_ns is not None,
            "H_ms": None if self.H_ns is None else self.H_ns / _MS,
            "target_ms": None if self.target_ns is None else self.target_ns / _MS,
            "speed_m_s": round(self.speed_m_s, 4), "accel_m_s2": round(self.accel_m_s2, 4),
            "inserted": c.inserted, "late": c.late, "stale": c.stale,
            "corrections": c.corrections, "interpolated": c.interpolated,
            "extrapolated": c.extrapolated, "held": c.held,
            "late_fraction": c.late_fraction,
            "extrapolated_fraction": c.extrapolated_fraction,
        }

