"""Quaternion model (2.60)–(2.62): the virtual (y-up) and the real (z-up) vehicle are
the same physics seen through q_r←v (3.10)–(3.12)."""

from __future__ import annotations

import numpy as np

from common.maths.frames import attitude_v_to_r, vector_v_to_r
from common.maths.quaternion import from_axis_angle
from common.models.params import QuadParams, RotorParams
from common.models.quaternion_model import QuaternionModel
from common.models.state import make_state
from common.sim.integrators import step_rigid_body


def map_state_v_to_r(x_v: np.ndarray) -> np.ndarray:
    """ξ, ξ̇ by (3.11), q by (3.12); Ω is a body vector, mapped like the body axes."""
    return make_state(vector_v_to_r(x_v[0:3]), vector_v_to_r(x_v[3:6]),
                      attitude_v_to_r(x_v[6:10]), vector_v_to_r(x_v[10:13]))


def test_virtual_and_real_models_fly_the_same_motion():
    p = QuadParams("t", 0.42, np.diag([2.24e-3, 2.99e-3, 4.80e-3]), 9.81,
                   RotorParams(0.125, 8.05e-6, 2.42e-7, 2.06, 0.0))
    virtual = QuaternionModel.from_params(p, up="y")
    real = QuaternionModel.from_params(p, up="z")
    x_v = make_state([1.0, 2.0, 3.0], [0.1, -0.2, 0.3], from_axis_angle([1.0, 1.0, 0.0], 0.3),
                     [0.5, -0.4, 0.3])
    x_r = map_state_v_to_r(x_v)
    dt = 0.002
    for k in range(500):  # 1 s of a tilting, climbing manoeuvre
        t = k * dt
        T = p.hover_thrust_N * (1.0 + 0.3 * np.sin(3.0 * t))
        tau_v = 1e-3 * np.array([np.sin(2.0 * t), np.cos(t), -np.sin(1.5 * t)])
        x_v = step_rigid_body(virtual, x_v, T, tau_v, dt)
        x_r = step_rigid_body(real, x_r, T, vector_v_to_r(tau_v), dt)
    np.testing.assert_allclose(map_state_v_to_r(x_v), x_r, atol=1e-10)
    assert np.linalg.norm(x_r[0:3] - vector_v_to_r([1.0, 2.0, 3.0])) > 0.1  # it moved
