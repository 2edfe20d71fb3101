"""Fixed-step integration (SPEC 3): classical RK4 with the input held over the step.

Works on one state (13,) or a batch (N, 13) alike: the derivative function decides.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from common.maths.quaternion import Array

Derivative = Callable[..., Array]


def rk4_step(f: Derivative, x: Array, dt_s: float, *u: object) -> Array:
    """One RK4 step of ẋ = f(x, *u) with u held constant (zero-order hold)."""
    k1 = f(x, *u)
    k2 = f(x + (0.5 * dt_s) * k1, *u)
    k3 = f(x + (0.5 * dt_s) * k2, *u)
    k4 = f(x + dt_s * k3, *u)
    return x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def renormalise_quaternion(x: Array, sl: slice = slice(6, 10)) -> Array:
    """Project the attitude back onto the unit sphere after a step (SPEC 3), in place."""
    q = x[..., sl]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return x


def step_rigid_body(model: object, x: Array, thrust_N: object, torque_Nm: object,
                    dt_s: float) -> Array:
    """RK4 step of a quaternion-state model followed by renormalisation of q."""
    x_next = rk4_step(model.derivative, x, dt_s, thrust_N, torque_Nm)  # type: ignore[attr-defined]
    return renormalise_quaternion(x_next)
