"""common.stats.RollingWindow: the one rolling window behind every percentile the link,
the two loops and the relay report."""

from __future__ import annotations

import numpy as np
import pytest

from common.stats import RollingWindow


def test_an_empty_window_has_no_percentile_and_no_last_sample() -> None:
    w = RollingWindow(4)
    assert len(w) == 0 and not w
    assert w.percentile(50) is None and w.percentiles([50, 99]) is None
    assert w.last is None and w.sum() == 0.0 and w.values().shape == (0,)


def test_the_window_keeps_only_the_newest_samples() -> None:
    w = RollingWindow(3)
    for x in (1.0, 2.0, 3.0, 4.0, 5.0):
        w.append(x)
    assert len(w) == 3 and w.last == 5.0
    np.testing.assert_array_equal(w.values(), [3.0, 4.0, 5.0])
    assert w.sum() == 12.0
    assert w.percentile(0) == 3.0 and w.percentile(100) == 5.0


def test_percentiles_are_numpys_over_the_window() -> None:
    rng = np.random.default_rng(4)
    x = rng.exponential(2.0, 1000)
    w = RollingWindow(256)
    for v in x:
        w.append(float(v))
    tail = x[-256:]
    assert w.percentiles([50, 90, 99]) == pytest.approx(np.percentile(tail, [50, 90, 99]),
                                                         rel=0, abs=0)
    assert w.percentile(99, of=lambda v: np.abs(v - 2.0)) == pytest.approx(
        np.percentile(np.abs(tail - 2.0), 99), rel=0, abs=0)


def test_a_copy_does_not_follow_later_samples() -> None:
    w = RollingWindow(2)
    w.append(1.0)
    c = w.copy()
    w.append(2.0)
    w.append(3.0)
    np.testing.assert_array_equal(c.values(), [1.0])
    np.testing.assert_array_equal(w.values(), [2.0, 3.0])


def test_clear_empties_the_window() -> None:
    w = RollingWindow(2)
    w.append(1.0)
    w.clear()
    assert not w and w.percentile(50) is None


def test_a_window_needs_at_least_one_sample() -> None:
    with pytest.raises(ValueError, match="size must be >= 1"):
        RollingWindow(0)


def test_running_rms_keeps_count_rms_and_max_in_constant_memory() -> None:
    from common.stats import RunningRms

    r = RunningRms()
    assert r.rms is None and r.n == 0
    for e in (3.0, 4.0, 0.0):
        r.add(e)
    assert r.n == 3 and r.max == 4.0
    assert r.rms == pytest.approx(np.sqrt(25.0 / 3.0))
    r.add(2.0, norm_sq=4.0)
    assert r.sum_sq == 29.0
