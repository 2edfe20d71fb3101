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


# -- the ring behind the windows (a deque of Python numbers cost ~40 B a sample) -------

def test_ring_keeps_the_newest_in_order_across_the_wrap() -> None:
    from common.stats import Ring

    r = Ring(5)
    assert len(r) == 0 and r.ordered().size == 0
    for x in range(12):
        r.append(float(x))
    assert len(r) == 5 and r.ordered().tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert r.tail(2).tolist() == [10.0, 11.0] and r.tail(99).tolist() == r.ordered().tolist()
    assert r.last() == 11.0
    c = r.copy()
    r.append(12.0)
    assert c.ordered().tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]  # the copy is its own
    r.clear()
    assert len(r) == 0


def test_rolling_window_gives_what_the_deque_gave() -> None:
    """Percentiles, sum, last and iteration against a deque reference on the same data."""
    import collections

    rng = np.random.default_rng(7)
    w, ref = RollingWindow(300), collections.deque[float](maxlen=300)
    for x in rng.normal(10.0, 3.0, 1000):
        w.append(float(x))
        ref.append(float(x))
    assert list(w) == list(ref) and w.last == ref[-1]
    assert w.sum() == float(sum(ref))
    assert w.percentiles([50, 99]) == [float(v) for v in np.percentile(list(ref), [50, 99])]


def test_delay_window_gives_what_the_deque_gave() -> None:
    """The ring-based DelayWindow against the deque one it replaced, times out of order
    included: recent medians and percentiles bit for bit."""
    import collections
    import math

    from common.link.clock import DelayWindow, _median

    rng = np.random.default_rng(3)
    w = DelayWindow(recent_s=0.25, max_samples=500)
    ts: collections.deque[int] = collections.deque(maxlen=500)
    ds: collections.deque[int] = collections.deque(maxlen=500)
    t = 0
    for k in range(2000):
        t += int(rng.integers(2_000_000, 15_000_000)) - (30_000_000 if k % 97 == 0 else 0)
        d = int(rng.integers(20_000_000, 90_000_000))
        w.add(t, d)
        ts.append(t)
        ds.append(d)
        if k % 37 == 0:
            end = ts[-1]
            vals: list[float] = []
            for tt, dd in zip(reversed(ts), reversed(ds), strict=True):
                if tt < end - 250_000_000:
                    break
                vals.append(dd)
            assert w.recent_ms() == _median(vals) / 1e6
            s = sorted(ds)
            for p in (50.0, 90.0, 99.0):
                k_ = min(len(s) - 1, max(0, math.ceil(p / 100.0 * len(s)) - 1))
                assert w.percentile_ms(p, fresh=True) == s[k_] / 1e6
    assert w.last_ms() == ds[-1] / 1e6 and len(w) == 500 and w.count == 2000
