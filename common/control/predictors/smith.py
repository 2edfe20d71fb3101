"""Smith predictor for the first-order-plus-dead-time example (4.22)–(4.23), Fig. 4.5.

Process G_r(s) = K e^{−h s} / (τ s + 1) with K = 5.6, τ = 40.2 s, h = 93.9 s; PI
controller k_p (1 + 1 / (T_i s)) with k_p = 0.0501, T_i = 47.3 s. The Smith scheme
feeds back y + ŷ_p(t) − ŷ_p(t − h): the delay-free model output replaces the delayed
measurement, the difference y − ŷ_p(t − h) corrects for model error and disturbances.

Discrete time at step dt with exact zero-order-hold discretisation of the lag:
y_{k+1} = a y_k + K (1 − a) u_k, a = e^{−dt/τ}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.maths.delay_line import DelayLine, delay_steps
from common.maths.quaternion import Array


@dataclass(frozen=True)
class FirstOrderDeadTime:
    """G(s) e^{−hs} = K e^{−hs} / (τ s + 1)  (4.22)."""

    gain: float = 5.6
    tau_s: float = 40.2
    delay_s: float = 93.9

    def zoh(self, dt_s: float) -> tuple[float, float]:
        """(a, b) of y_{k+1} = a y_k + b u_k."""
        a = float(np.exp(-dt_s / self.tau_s))
        return a, self.gain * (1.0 - a)


@dataclass(frozen=True)
class PIController:
    """k_p (1 + 1/(T_i s)) (4.23), as u_k = k_p (e_k + dt/T_i Σ_{i≤k} e_i)."""

    k_p: float = 0.0501
    T_i_s: float = 47.3


class SmithPredictor:
    """Fig. 4.5 for N rows: ``feedback(y)`` returns y + ŷ_p(t) − ŷ_p(t − h)."""

    def __init__(self, model: FirstOrderDeadTime, dt_s: float, delay_s: ArrayLike,
                 n_rows: int = 1) -> None:
        self.a, self.b = model.zoh(dt_s)
        self.y_hat = np.zeros(n_rows)
        self._delayed = DelayLine(np.broadcast_to(delay_steps(delay_s, dt_s), (n_rows,)),
                                  np.zeros((n_rows, 1)))
        self.y_hat_delayed = np.zeros(n_rows)

    def feedback(self, y: ArrayLike) -> Array:
        return np.asarray(y, float) + self.y_hat - self.y_hat_delayed

    def update(self, u: ArrayLike) -> None:
        """Advance the delay-free model ŷ_p with the input just issued."""
        self.y_hat = self.a * self.y_hat + self.b * np.asarray(u, float)
        self.y_hat_delayed = self._delayed.push(self.y_hat[:, None])[:, 0]
