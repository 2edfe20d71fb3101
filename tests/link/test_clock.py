"""Clock offset, skew and one-way delay from the wire's stamps (common.link.clock, design §9)."""

from __future__ import annotations

import random

import pytest

from common.link.clock import (
    ArtificialClock,
    ClockEstimator,
    DelayWindow,
    TimesyncSample,
    link_clock,
    offset_ns,
    round_trip_ns,
)

MS = 1_000_000
S = 1_000_000_000


def exchange(*, duration_s: float, offset_s: float, skew_ppm: float, delay_ms: float,
             jitter_ms: float, up_extra_ms: float = 0.0, seed: int = 1,
             rate_hz: float = 100.0) -> list[tuple[TimesyncSample, float, float]]:
    """The master's samples of a simulated 100 Hz exchange; (sample, true θ at t4, true
    one-way down). The master's clock is true time; the slave's runs offset + skew fast.
    Delays are uniform delay ± jitter each way (up also + up_extra_ms)."""
    rng = random.Random(seed)
    k = skew_ppm * 1e-6
    off = offset_s * S

    def slave_clock(t: float) -> int:
        return round(t + off + k * t)

    period = S / rate_hz
    ups = []  # (master send t1, slave receive true time)
    t = 0.0
    while t < duration_s * S:
        d = (delay_ms + up_extra_ms + rng.uniform(-jitter_ms, jitter_ms)) * MS
        ups.append((round(t), t + d))
        t += period
    ups.sort(key=lambda u: u[1])
    out = []
    t = 0.3 * period
    j = 0
    last: tuple[int, float] | None = None  # newest master message heard: (t1, recv time)
    while t < duration_s * S:
        while j < len(ups) and ups[j][1] <= t:
            if last is None or ups[j][0] > last[0]:
                last = ups[j]
            j += 1
        if last is not None:
            t1, t_recv = last
            t2 = slave_clock(t_recv)
            t3 = slave_clock(t)
            d_down = (delay_ms + rng.uniform(-jitter_ms, jitter_ms)) * MS
            t4 = round(t + d_down)
            out.append((TimesyncSample(t1, t2, t3, t4), off + k * t4, d_down))
        t += period
    out.sort(key=lambda x: x[0].t4_ns)
    return out


def test_offset_and_round_trip_are_the_ntp_formulas():
    # peer 5 ms ahead; 3 ms out, 7 ms back, held 2 ms: θ = (8 − 5)/2 + ..., δ = 10 ms
    t1, t2, t3, t4 = 100 * MS, 108 * MS, 110 * MS, 112 * MS
    assert offset_ns(t1, t2, t3, t4) == pytest.approx(((t2 - t1) + (t3 - t4)) / 2)
    assert round_trip_ns(t1, t2, t3, t4) == (t4 - t1) - (t3 - t2) == 10 * MS
    s = TimesyncSample(t1, t2, t3, t4)
    assert s.theta_ns == 3 * MS and s.delta_ns == 10 * MS


def test_symmetric_jittery_path_gives_the_offset_within_a_millisecond_despite_skew():
    est = ClockEstimator()
    samples = exchange(duration_s=30, offset_s=1000.0, skew_ppm=100.0, delay_ms=40.0,
                       jitter_ms=10.0)
    errors = []
    for s, theta, _ in samples:
        est.add(s)
        if s.t4_ns > 10 * S:
            errors.append(est.offset_ns(s.t4_ns) - theta)
    assert max(abs(e) for e in errors) < 1.0 * MS, max(abs(e) for e in errors)
    assert est.estimate().skew_ppm == pytest.approx(100.0, abs=20.0)


def test_one_way_delays_follow_from_the_offset():
    est = ClockEstimator()
    worst = 0.0
    for s, _, d_down in exchange(duration_s=20, offset_s=-3.0, skew_ppm=-50.0,
                                 delay_ms=40.0, jitter_ms=10.0, seed=3):
        est.add(s)
        if s.t4_ns > 5 * S:
            d_est = s.t4_ns - est.to_local(s.t3_ns)
            worst = max(worst, abs(d_est - d_down))
    assert worst < 1.0 * MS, worst / MS


def test_asymmetry_is_unobservable_half_of_it_lands_in_the_offset():
    est = ClockEstimator()
    for s, _, _ in exchange(duration_s=10, offset_s=2.0, skew_ppm=0.0, delay_ms=20.0,
                            jitter_ms=1.0, up_extra_ms=30.0):
        est.add(s)
    bias = est.offset_ns(10 * S) - 2.0 * S
    assert bias == pytest.approx(15.0 * MS, abs=1.0 * MS)  # (d_up − d_down)/2


def test_shared_and_synced_modes_pin_the_offset_at_zero():
    for mode in ("shared", "synced"):
        est = ClockEstimator(mode)
        assert est.known and est.offset_ns(0) == 0.0 and est.to_local(123) == 123
        for s, _, _ in exchange(duration_s=3, offset_s=1.0, skew_ppm=0.0, delay_ms=5.0,
                                jitter_ms=1.0):
            est.add(s)
        assert est.offset_ns(0) == 0.0
        assert est.measured().offset_ns == pytest.approx(1.0 * S, abs=2 * MS)


def test_a_clock_step_is_followed_after_a_few_bins():
    est = ClockEstimator()
    samples = exchange(duration_s=20, offset_s=0.0, skew_ppm=0.0, delay_ms=10.0,
                       jitter_ms=2.0)
    for s, _, _ in samples:
        if s.t4_ns > 10 * S:  # the peer's clock jumps 0.5 s forward
            s = TimesyncSample(s.t1_ns, s.t2_ns + S // 2, s.t3_ns + S // 2, s.t4_ns)
        est.add(s)
    assert est.resets >= 1
    assert est.offset_ns(20 * S) == pytest.approx(0.5 * S, abs=2 * MS)


def test_impossible_round_trips_are_refused():
    est = ClockEstimator()
    assert not est.add(TimesyncSample(10, 0, 0, 5))  # δ < 0
    assert est.rejected == 1 and not est.known
    assert est.add(TimesyncSample(0, 5, 6, 10))
    assert est.known and est.last_rtt_ns == 9


def test_artificial_clock_runs_offset_and_fast():
    t = [1_000 * S]
    clk = ArtificialClock(lambda: t[0], offset_s=1000.0, skew_ppm=100.0)
    assert clk() == 2_000 * S
    t[0] += 10 * S
    assert clk() == 2_010 * S + 1 * MS  # 100 ppm of 10 s
    assert link_clock("shared") is not link_clock("shared", test_offset_s=1.0)


def test_delay_window_recent_median_and_percentiles():
    w = DelayWindow(recent_s=0.5)
    for i in range(100):
        w.add(i * 10 * MS, (50 if i < 50 else 250) * MS)
    assert w.recent_ms() == 250.0
    assert w.percentile_ms(50) == 50.0 and w.percentile_ms(99) == 250.0


def test_synced_mode_stamps_with_the_realtime_clock():
    import time

    from common.link.clock import base_clock

    assert base_clock("synced") is time.time_ns
    assert base_clock("estimate") is time.monotonic_ns is base_clock("shared")
    clk = link_clock("synced", test_offset_s=2.0)
    assert abs(clk() - time.time_ns() - 2 * S) < 0.1 * S
    with pytest.raises(ValueError, match="clock mode"):
        base_clock("gps")  # type: ignore[arg-type]


def test_a_kernel_stamp_is_read_in_the_endpoints_own_clock() -> None:
    """Receive stamps come in CLOCK_MONOTONIC; an endpoint on the wall clock, or on a
    test's offset and skewed clock, reads them in its own; a test's fake clock gets none."""
    import time

    from common.link.clock import ArtificialClock, from_monotonic

    t = time.monotonic_ns() - 30_000_000
    assert from_monotonic(time.monotonic_ns)(t) == t  # type: ignore[misc]
    wall = from_monotonic(time.time_ns)
    assert wall is not None and abs(wall(t) - (time.time_ns() - 30_000_000)) < 2_000_000
    skewed = ArtificialClock(time.monotonic_ns, offset_s=2.5, skew_ppm=200.0)
    conv = from_monotonic(skewed)
    assert conv is not None and conv(t) == skewed.at(t)
    assert abs(conv(t) - (skewed() - 30_000_000)) < 2_000_000
    assert from_monotonic(lambda: 0) is None
