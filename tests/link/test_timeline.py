"""The reference timeline (common.link.timeline): exact interpolation, bounded
extrapolation, no step when a late sample lands, never back in time, H for the error."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from common.link.playout import PlayoutConfig
from common.link.timeline import (
    ReferenceTimeline,
    TimelineConfig,
    TimelinePoint,
    extrapolate,
    hermite,
    timeline_delay_ns,
)

MS = 1_000_000
Q0 = np.array([1.0, 0.0, 0.0, 0.0])


def cubic(coef: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """ξ(t) = c0 + c1 t + c2 t² + c3 t³ per axis (coef: 4 × 3) and ξ̇(t)."""
    xi = coef[0] + coef[1] * t_s + coef[2] * t_s**2 + coef[3] * t_s**3
    v = coef[1] + 2 * coef[2] * t_s + 3 * coef[3] * t_s**2
    return xi, v


def point(coef: np.ndarray, t_ns: int) -> TimelinePoint:
    xi, v = cubic(coef, t_ns / 1e9)
    return TimelinePoint(t_ns, xi, v, Q0)


def sine_point(t_ns: int, w: float = 2.0, amp: float = 1.0) -> TimelinePoint:
    t = t_ns / 1e9
    xi = np.array([amp * np.sin(w * t), amp * np.cos(w * t), 1.0])
    v = np.array([amp * w * np.cos(w * t), -amp * w * np.sin(w * t), 0.0])
    return TimelinePoint(t_ns, xi, v, Q0)


def fixed(h_ms: float, **kw: float) -> ReferenceTimeline:
    return ReferenceTimeline(TimelineConfig(**kw), PlayoutConfig(fixed_ms=h_ms))


def test_hermite_is_exact_on_cubic_trajectories() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        coef = rng.normal(size=(4, 3)) * np.array([1, 2, 5, 20])[:, None]
        t0 = int(rng.integers(0, 10**9))
        p0, p1 = point(coef, t0), point(coef, t0 + 10 * MS)
        for t in rng.integers(t0, t0 + 10 * MS, size=20):
            xi, v = hermite(p0, p1, int(t))
            want_xi, want_v = cubic(coef, int(t) / 1e9)
            np.testing.assert_allclose(xi, want_xi, atol=1e-9)
            np.testing.assert_allclose(v, want_v, atol=1e-7)


def test_hermite_is_not_exact_on_a_quartic() -> None:
    """The claim is cubic, and no more: a t⁴ term is not reproduced."""
    p0 = TimelinePoint(0, np.zeros(3), np.zeros(3), Q0)
    p1 = TimelinePoint(100 * MS, np.full(3, 0.1**4), np.full(3, 4 * 0.1**3), Q0)
    xi, _ = hermite(p0, p1, 50 * MS)
    assert abs(xi[0] - 0.05**4) > 1e-6


def test_the_timeline_plays_a_cubic_exactly_when_every_sample_is_in_time() -> None:
    coef = np.array([[0, 0, 1], [0.5, -0.3, 0], [0.4, 0.2, -0.1], [-0.2, 0.1, 0.05]])
    tl = fixed(50.0)
    played = []
    j = 0
    for k in range(300):  # 2 ms ticks; a sample every 10 ms, arriving 30 ms after it
        now = 100 * MS + k * 2 * MS
        while j * 10 * MS + 30 * MS <= now:
            tl.insert(point(coef, j * 10 * MS))
            j += 1
        out = tl.play(now)
        if out is not None:
            played.append(out)
            want_xi, want_v = cubic(coef, out.t_ns / 1e9)
            np.testing.assert_allclose(out.xi, want_xi, atol=1e-9)
            np.testing.assert_allclose(out.xi_dot, want_v, atol=1e-7)
            assert out.kind == "interpolated"
    assert len(played) > 250
    assert tl.counts.late == 0 and tl.counts.corrections == 0


def test_extrapolation_is_bounded_by_the_horizon() -> None:
    p = TimelinePoint(0, np.array([1.0, 2.0, 3.0]), np.array([2.0, -1.0, 0.5]), Q0)
    for gap_ms in (0, 10, 99, 100, 101, 500, 10_000):
        xi, v, held = extrapolate(p, gap_ms * MS, horizon_s=0.1)
        assert np.linalg.norm(xi - p.xi) <= np.linalg.norm(p.xi_dot) * 0.1 + 1e-12
        assert held == (gap_ms > 100)
        np.testing.assert_array_equal(v, p.xi_dot)
    tl = fixed(20.0, horizon_ms=100.0)
    tl.insert(p)
    for now_ms in range(20, 3000, 7):  # the stream stopped: the output stops too
        out = tl.play(now_ms * MS)
        assert out is not None
        assert np.linalg.norm(out.xi - p.xi) <= np.linalg.norm(p.xi_dot) * 0.1 + 1e-12
    assert tl.counts.held > 0 and tl.counts.extrapolated > 0


def _fly(stall_ms: float, fade: bool = True) -> tuple[float, float, int]:
    """A 2 rad/s circle of 1 m sampled every 10 ms, 40 ms one way, H = 55 ms (the delay
    plus one interval: the next sample is there before the played instant passes the
    last). Every 0.5 s the link stalls for ``stall_ms`` and then delivers what it held
    at once, in order. The largest change of the played position between 2 ms ticks,
    the largest distance from the true curve, and the corrections made."""
    tl = fixed(55.0)
    if not fade:
        tl._correct = lambda tp: None  # type: ignore[method-assign]  # the test's foil
    arrivals = []
    for j in range(300):
        t = j * 10 * MS
        start = (t // (500 * MS)) * 500 * MS + 100 * MS
        arrive = t + 40 * MS
        if stall_ms and start <= arrive < start + round(stall_ms * MS):
            arrive = start + round(stall_ms * MS)
        arrivals.append((arrive, t))
    arrivals.sort()
    step = err = 0.0
    prev = None
    i = 0
    for k in range(1400):
        now = 60 * MS + k * 2 * MS
        while i < len(arrivals) and arrivals[i][0] <= now:
            tl.insert(sine_point(arrivals[i][1]))
            i += 1
        out = tl.play(now)
        if out is None:
            continue
        if prev is not None:
            step = max(step, float(np.linalg.norm(out.xi - prev)))
        err = max(err, float(np.linalg.norm(out.xi - sine_point(out.t_ns).xi)))
        prev = out.xi
    return step, err, tl.counts.corrections


def test_a_late_sample_lands_without_a_step() -> None:
    smooth, err0, corrections0 = _fly(stall_ms=0.0)  # never late
    assert corrections0 == 0 and err0 < 1e-4
    assert smooth == pytest.approx(2 * 2e-3, rel=0.05)  # speed 2 m/s × 2 ms
    step, err, corrections = _fly(stall_ms=60.0)
    assert corrections >= 5
    assert step <= 1.1 * smooth, (step, smooth)
    assert err < 1e-2  # ½ a τ² = 7 mm after 60 ms at 4 m/s²: millimetres
    unfaded, _, _ = _fly(stall_ms=60.0, fade=False)
    assert unfaded > 1.6 * smooth  # the foil: without the fade, a step


def test_the_played_time_never_goes_back() -> None:
    tl = ReferenceTimeline(TimelineConfig(), PlayoutConfig(fixed_ms=10.0))
    for j in range(100):
        tl.insert(sine_point(j * 10 * MS))
    times = []
    for k, h_ms in enumerate([10.0] * 50 + [200.0] * 50 + [5.0] * 50):
        tl.H_ns = h_ms * MS  # H jumps up: the played time stands still, never goes back
        out = tl.play(100 * MS + k * 2 * MS)
        assert out is not None
        times.append(out.t_ns)
    assert all(b >= a for a, b in itertools.pairwise(times))


def test_a_sample_too_old_to_matter_is_stale() -> None:
    tl = fixed(20.0)
    for j in range(10):
        tl.insert(sine_point(j * 10 * MS))
    tl.play(100 * MS)  # plays 80 ms
    assert not tl.insert(sine_point(75 * MS))  # older than the played instant and newest
    assert tl.counts.stale == 1 and tl.counts.late == 1
    assert tl.insert(sine_point(95 * MS))  # played, but newer than anything known


def test_a_late_sample_inside_the_playing_interval_is_used() -> None:
    tl = fixed(15.0)
    for j in [*range(8), 10]:  # 0..70 ms and 100 ms: 80 and 90 are late
        tl.insert(sine_point(j * 10 * MS))
    before = tl.play(100 * MS)  # 85 ms: interpolated between 70 and 100
    assert before is not None and before.kind == "interpolated"
    assert tl.insert(sine_point(80 * MS))  # its instant is played, yet it bends the rest
    assert tl.counts.late == 1 and tl.counts.stale == 0 and tl.counts.corrections == 1
    out = tl.play(102 * MS)
    assert out is not None
    assert np.linalg.norm(out.xi - before.xi) < 2 * 2.0 * 2e-3  # no step


def test_a_new_session_starts_the_trajectory_again() -> None:
    tl = fixed(20.0)
    for j in range(10):
        tl.insert(sine_point(j * 10 * MS))
    assert tl.play(100 * MS) is not None
    tl.reset()
    assert tl.play(102 * MS) is None
    tl.insert(sine_point(0))  # the new master's clock of trajectory may be anywhere
    out = tl.play(300 * MS)  # 280 ms past it: extrapolated 100 ms, then held
    assert out is not None and out.kind == "held"


def test_h_is_the_delay_plus_one_interval_on_a_constant_link() -> None:
    d = np.full(500, 100 * MS)
    assert timeline_delay_ns(d, 1.0, 2.0, 0.1) == pytest.approx(100 * MS)
    assert timeline_delay_ns(d, 1.0, 2.0, 0.1, interval_s=0.01) == pytest.approx(110 * MS)


def test_h_trades_lag_against_extrapolation() -> None:
    rng = np.random.default_rng(3)
    d = (200 + rng.pareto(2.0, 2000) * 30) * MS  # a heavy tail above 200 ms
    p50, p99 = np.percentile(d, [50, 99])  # no bound on drops here (max_drop 0.5)
    moving = timeline_delay_ns(d, 1.0, 2.0, 0.1)
    assert moving == pytest.approx(p50, abs=1 * MS)  # lag dominates: the median
    still = timeline_delay_ns(d, 0.01, 20.0, 0.1)
    assert p50 + 5 * MS < still <= p99  # nearly still, hard accelerations: wait longer


def test_adaptive_h_follows_the_rule_and_slews() -> None:
    tl = ReferenceTimeline(TimelineConfig(), PlayoutConfig())
    for k in range(1000):  # 10 s at 100 Hz: 60 ms one way
        now = k * 10 * MS
        tl.insert(sine_point(now - 60 * MS))
        tl.observe(now, 60 * MS)
    assert tl.H_ns == pytest.approx(70 * MS, abs=0.5 * MS)  # + the 10 ms interval
    snap = tl.snapshot()
    assert snap["rule"] == "timeline" and snap["H_ms"] == pytest.approx(70, abs=0.5)


def test_h_keeps_the_late_drops_within_max_drop() -> None:
    rng = np.random.default_rng(4)
    d = (200 + rng.pareto(2.0, 4000) * 30) * MS
    h = timeline_delay_ns(d, 1.0, 2.0, 0.1, interval_s=0.01, max_drop=0.02)
    dropped = float(np.mean(d > h + 10 * MS))  # more than one interval past its instant
    assert dropped <= 0.02 + 1e-3
    assert h == pytest.approx(np.percentile(d, 98) - 10 * MS, abs=2 * MS)


def _reordering_link(jitter_ms: float, seconds: float = 25.0,
                     seed: int = 7) -> tuple[ReferenceTimeline, list[float]]:
    """References at 100 Hz through 100 ± ``jitter_ms`` (uniform, as the relay's
    ``delay 100ms 50ms``): overtaken ones arrive after newer ones; the slave ticks at
    500 Hz."""
    import heapq

    rng = np.random.default_rng(seed)
    tl = ReferenceTimeline(TimelineConfig(), PlayoutConfig())
    arrivals = [(s + round((100 + rng.uniform(-jitter_ms, jitter_ms)) * MS), s)
                for s in range(0, round(seconds * 1e9), 10 * MS)]
    heapq.heapify(arrivals)
    H, now = [], 0
    while arrivals:
        now += 2 * MS
        while arrivals and arrivals[0][0] <= now:
            a, s = heapq.heappop(arrivals)
            tl.observe(a, a - s)
            tl.insert(sine_point(s))
        tl.play(now)
        if tl.H_ns is not None:
            H.append(tl.H_ns / MS)
    return tl, H


def test_on_a_reordering_link_the_interval_is_the_senders_and_drops_stay_within_max_drop(
        ) -> None:
    """Δ is the sending interval though a third of the samples are overtaken (the newest
    arrivals alone are 20 ms apart there), so H stays above the (1 − max_drop) quantile
    of the delay less Δ and at most ~1 % of the samples are dropped (7.8 % live before)."""
    tl, H = _reordering_link(50.0)
    c = tl.counts
    assert tl.interval_s == pytest.approx(0.010, abs=1e-4)
    assert np.median(H[len(H) // 2:]) >= 150 - 10 - 3  # q99 of 100 ± 50 less Δ, ± noise
    assert c.stale / (c.inserted + c.stale) <= 0.015, tl.snapshot()
