"""The soak's verdicts (lab/soak/judge.py): each criterion passes the runs it should and
fails a leak, a drift and a file that stops growing linearly."""

from __future__ import annotations

import numpy as np

from lab.soak.judge import linear_growth, no_growth, rss_growth, theil_sen_slope

T = np.arange(1.0, 61.0)  # one sample a minute for an hour


def noisy(base: float, sd: float, seed: int = 0) -> np.ndarray:
    return base + np.random.default_rng(seed).normal(0.0, sd, len(T))


def test_rss_flat_with_noise_and_a_spike_passes() -> None:
    rss = noisy(200.0, 1.0)
    rss[30] += 40.0  # one sample in a transient: medians ignore it
    g = rss_growth(T, list(rss))
    assert g.passed and abs(g.growth_mb or 0) < 3 and g.samples == 56
    assert g.max_above_start_mb is not None and g.max_above_start_mb > 35


def test_rss_warmup_growth_is_left_out() -> None:
    rss = np.where(T < 5, 150.0 + 10 * T, 200.0)  # +50 MB in the first five minutes
    assert rss_growth(T, list(rss)).passed


def test_rss_leak_of_a_third_of_a_mb_a_minute_fails() -> None:
    g = rss_growth(T, list(noisy(200.0, 0.5) + 0.3 * T))
    assert not g.passed and 14 < (g.growth_mb or 0) < 20
    assert g.slope_mb_per_h is not None and 15 < g.slope_mb_per_h < 21


def test_rss_too_few_samples_or_a_dead_process_fails() -> None:
    assert not rss_growth(T[:8], [200.0] * 8).passed  # 3 after the warm-up
    gone: list[float | None] = [200.0] * 10 + [None] * 50
    assert not rss_growth(T, gone).passed


def test_theil_sen_ignores_outliers() -> None:
    v = 2.0 * T
    v[::10] = 1e6
    assert theil_sen_slope(T, v) == 2.0
    assert theil_sen_slope([1.0, 1.0], [0.0, 5.0]) is None


def test_timing_noise_passes_and_a_drift_fails() -> None:
    p99 = np.abs(noisy(12.0, 2.0, seed=1))
    assert no_growth(T, list(p99), abs_tol=1.0).passed
    drift = p99 + 0.5 * T  # +30 ms over the hour: the last third far above the second
    t = no_growth(T, list(drift), abs_tol=1.0)
    assert not t.passed and (t.last_third or 0) > (t.bound or 0)


def test_timing_an_early_improvement_is_not_a_pass_by_accident() -> None:
    # high in the first third, flat after: judged against the second third, passes
    v = np.where(T < 25, 30.0, 10.0)
    assert no_growth(T, list(v)).passed
    # flat, then a step up in the last third: fails
    v = np.where(T > 45, 30.0, 10.0)
    assert not no_growth(T, list(v), abs_tol=1.0).passed


def test_timing_counts_at_zero_use_the_absolute_floor() -> None:
    overruns = np.zeros(len(T))
    overruns[50] = 3  # one bad minute at the end: within the floor of 5
    assert no_growth(T, list(overruns), abs_tol=5.0).passed
    overruns[40:] = 8
    assert not no_growth(T, list(overruns), abs_tol=5.0).passed


def test_log_growing_at_a_constant_rate_is_linear() -> None:
    size = 1e6 * T + np.random.default_rng(2).normal(0, 2e4, len(T))
    lin = linear_growth(T, list(size))
    assert lin.passed and abs((lin.rate_bytes_per_min or 0) - 1e6) < 2e4


def test_log_that_slows_down_or_speeds_up_fails() -> None:
    slower = np.where(T < 40, 1e6 * T, 4e7 + 2e5 * (T - 40))  # stops writing most of it
    assert not linear_growth(T, list(slower)).passed
    faster = 1e6 * T + 5e4 * np.maximum(0.0, T - 40) ** 2
    assert not linear_growth(T, list(faster)).passed


def test_log_that_does_not_grow_is_flat_and_linear() -> None:
    lin = linear_growth(T, [5000.0] * len(T))
    assert lin.passed and lin.rate_bytes_per_min == 0.0
