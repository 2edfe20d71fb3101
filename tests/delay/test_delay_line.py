"""Delay line: u_plant(k) = u(k − n) with the stated initial history, batched and single."""

import numpy as np
import pytest

from common.maths.delay_line import DelayLine, delay_steps


def test_single_row_delays_by_n_steps_with_history():
    line = DelayLine(3, history=[-1.0])
    out = [float(line.push([float(k)])[0]) for k in range(6)]
    assert out == [-1.0, -1.0, -1.0, 0.0, 1.0, 2.0]


def test_zero_delay_passes_through():
    line = DelayLine(0, history=[5.0, 6.0])
    np.testing.assert_array_equal(line.push([1.0, 2.0]), [1.0, 2.0])


def test_batched_rows_have_their_own_delays():
    line = DelayLine([0, 1, 2], history=np.zeros(1))
    outs = np.array([line.push(np.full((3, 1), k + 1.0))[:, 0] for k in range(4)])
    np.testing.assert_array_equal(outs[:, 0], [1, 2, 3, 4])
    np.testing.assert_array_equal(outs[:, 1], [0, 1, 2, 3])
    np.testing.assert_array_equal(outs[:, 2], [0, 0, 1, 2])


def test_recent_is_newest_first_and_starts_as_history():
    line = DelayLine([2], history=[[7.0]], capacity=4)
    assert np.all(line.recent(4) == 7.0)
    for k in range(3):
        line.push([[float(k)]])
    np.testing.assert_array_equal(line.recent(4)[:, 0, 0], [2.0, 1.0, 0.0, 7.0])
    with pytest.raises(ValueError):
        line.recent(line.size + 1)


def test_delay_steps_rounds():
    np.testing.assert_array_equal(delay_steps([0.35, 0.5, 1.5], 0.01), [35, 50, 150])
