"""Simplified Newton–Euler model (2.29)–(2.32) and the longitudinal form (4.53)–(4.54)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common.models.euler_lagrange import ETA, ETA_DOT, VEL, EulerLagrangeModel, make_el_state
from common.models.newton_euler import LongitudinalModel, NewtonEulerModel

M, G = 1.0, 9.8  # Table 4.1
angle = st.floats(-1.2, 1.2)
thrust = st.floats(0.0, 40.0)

# How long one example takes on a loaded machine is not what these tests are about.
no_deadline = settings(deadline=None)


@no_deadline
@given(angle, angle, angle, thrust)
def test_translation_is_2_29_to_2_31_as_printed(psi, theta, phi, u):
    x = make_el_state(eta=[psi, theta, phi])
    acc = NewtonEulerModel(M, G).derivative(x, u, np.zeros(3))[VEL]
    expected = np.array([
        -u * np.sin(theta),  # (2.29)
        u * np.cos(theta) * np.sin(phi),  # (2.30)
        u * np.cos(theta) * np.cos(phi) - M * G,  # (2.31)
    ]) / M
    np.testing.assert_allclose(acc, expected, atol=1e-12)


@no_deadline
@given(angle, angle, angle, thrust)
def test_translation_is_euler_lagrange_with_roll_and_pitch_reversed(psi, theta, phi, u):
    """(2.29)–(2.30) are R(η) e_z of (2.12) with θ → −θ, φ → −φ (module docstring)."""
    ne = NewtonEulerModel(M, G).derivative(make_el_state(eta=[psi, theta, phi]), u, np.zeros(3))
    el = EulerLagrangeModel(M, np.diag([0.177, 0.177, 0.354]), G).derivative(
        make_el_state(eta=[psi, -theta, -phi]), u, np.zeros(3))
    np.testing.assert_allclose(ne[VEL], el[VEL], atol=1e-12)


@no_deadline
@given(st.tuples(angle, angle, angle).map(np.array), st.tuples(angle, angle, angle).map(np.array))
def test_rotation_is_the_commanded_euler_acceleration(eta_dot, accel):
    x = make_el_state(eta=[0.1, 0.2, 0.3], eta_dot=eta_dot)
    dx = NewtonEulerModel(M, G).derivative(x, M * G, accel)
    np.testing.assert_array_equal(dx[ETA], eta_dot)
    np.testing.assert_array_equal(dx[ETA_DOT], accel)


@no_deadline
@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-20.0, 20.0))
def test_altitude_law_4_59_cancels_the_tilt(theta, phi, r):
    model = NewtonEulerModel(M, G)
    x = make_el_state(eta=[0.0, theta, phi])
    u = model.altitude_thrust(x, r)
    np.testing.assert_allclose(model.derivative(x, u, np.zeros(3))[5], r / M, atol=1e-12)


@no_deadline
@given(st.floats(-1.2, 1.2), st.floats(-5.0, 5.0))
def test_longitudinal_model_is_newton_euler_at_constant_altitude(theta, u_theta):
    """(4.53)–(4.54): (2.29) and (2.31) with φ = 0 and u cos θ = m g."""
    ne = NewtonEulerModel(M, G)
    x = make_el_state(velocity=[0.3, 0.0, 0.0], eta=[0.0, theta, 0.0], eta_dot=[0.0, 0.7, 0.0])
    u = ne.altitude_thrust(x, 0.0)
    dx_ne = ne.derivative(x, u, [0.0, u_theta, 0.0])
    dx_lon = LongitudinalModel(G).derivative([0.0, 0.3, theta, 0.7], u_theta)
    np.testing.assert_allclose(dx_ne[5], 0.0, atol=1e-12)
    np.testing.assert_allclose(dx_lon, [0.3, dx_ne[3], 0.7, u_theta], atol=1e-12)
    np.testing.assert_allclose(dx_lon[1], -G * np.tan(theta), rtol=1e-12, atol=1e-12)


def test_longitudinal_model_is_vectorised():
    x = np.array([[0.0, 0.1, 0.2, 0.3], [1.0, -0.1, -0.2, 0.0]])
    dx = LongitudinalModel(G).derivative(x, np.array([0.5, -0.5]))
    for i in range(2):
        np.testing.assert_array_equal(dx[i], LongitudinalModel(G).derivative(x[i], [0.5, -0.5][i]))
