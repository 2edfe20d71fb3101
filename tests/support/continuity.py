"""The governor's continuity sweeps (design §8: nothing jumps): each stick across its
range, then each position and velocity component across ±0.3, and no step between
neighbouring inputs. Used by the envelope governor's and the obstacle avoidance's tests."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from common.control.virtual_pid import Sticks

Outputs = Callable[[Sticks, list[float]], np.ndarray]


def assert_continuous(outputs: Outputs, x: Sequence[float], *, base_sticks: Sequence[float],
                      stick_points: int, stick_tol: float, state_sticks: Sticks,
                      state_tol: float) -> None:
    """``outputs(sticks, state)`` moves by less than ``stick_tol`` between neighbouring
    values of each stick (the others at ``base_sticks``; ``stick_points`` over [−1, 1]),
    and by less than ``state_tol`` between neighbouring values of each position and
    velocity component of ``x`` (3001 over ±0.3, sticks ``state_sticks``)."""
    for k in range(4):
        prev = None
        for u in np.linspace(-1.0, 1.0, stick_points):
            s = list(base_sticks)
            s[k] = float(u)
            out = outputs(Sticks(*s), list(x))
            if prev is not None:
                assert np.abs(out - prev).max() < stick_tol, (list(x)[:6], k, u, out, prev)
            prev = out
    for j in range(6):
        prev = None
        for e in np.linspace(-0.3, 0.3, 3001):
            xx = list(x)
            xx[j] += float(e)
            out = outputs(state_sticks, xx)
            if prev is not None:
                assert np.abs(out - prev).max() < state_tol, (j, e, out, prev)
            prev = out
