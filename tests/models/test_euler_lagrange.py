"""Euler–Lagrange model (2.5)–(2.24), design §3: kinematics W_η against the quaternion
kinematics, 𝕁 against (2.23), the Christoffel C against an independent 𝕁̇ (skew-symmetry
of 𝕁̇ − 2C) and against Euler's equations, and whole trajectories against the
quaternion model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.maths.quaternion import qconj, qmul, qnormalize, to_matrix
from common.models.euler_lagrange import (
    ETA,
    ETA_DOT,
    ORDERS,
    EulerLagrangeModel,
    W_eta,
    W_eta_gradient,
    body_rate,
    coriolis,
    coriolis_vector,
    euler_of,
    from_quaternion_state,
    inertia_eta,
    inertia_eta_gradient,
    make_el_state,
    quaternion_of,
    rotation_matrix,
    thrust_axis,
    to_quaternion_state,
)
from common.models.quaternion_model import QuaternionModel
from common.models.state import make_state
from common.sim.integrators import rk4_step, step_rigid_body
from tests.support.strategies import unit_quaternions

H = 1e-30  # complex-step size: f'(x) v = Im f(x + iHv) / H, exact to rounding

eta_away_from_gimbal_lock = st.tuples(
    st.floats(-np.pi, np.pi), st.floats(-1.4, 1.4), st.floats(-np.pi, np.pi)
).map(np.array)
rates = st.tuples(*(st.floats(-5.0, 5.0),) * 3).map(np.array)
orders = st.sampled_from(ORDERS)

# How long one example takes on a loaded machine is not what these tests are about.
no_deadline = settings(deadline=None)


@st.composite
def inertias(draw: st.DrawFn) -> np.ndarray:
    """A symmetric positive-definite inertia, not diagonal in the body axes."""
    moments = np.array([draw(st.floats(0.5, 3.0)) for _ in range(3)])
    R = to_matrix(draw(unit_quaternions()))
    return R @ np.diag(moments) @ R.T


def complex_step(f, eta: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Directional derivative of f at η along ``direction``, independent of our gradients."""
    return np.imag(f(eta + 1j * H * direction)) / H


# -- kinematics --------------------------------------------------------------------------


def test_W_zyx_is_thesis_2_8_and_R_xyz_is_thesis_2_12():
    psi, theta, phi = 0.4, -0.7, 1.1
    S, C = np.sin, np.cos
    W_28 = np.array([
        [-S(theta), 0.0, 1.0],
        [C(theta) * S(phi), C(phi), 0.0],
        [C(theta) * C(phi), -S(phi), 0.0],
    ])
    np.testing.assert_allclose(W_eta([psi, theta, phi], "zyx"), W_28, atol=1e-15)
    sp, cp, st_, ct, sf, cf = S(psi), C(psi), S(theta), C(theta), S(phi), C(phi)
    R_212 = np.array([
        [cp * ct, -sp * ct, st_],
        [sp * cf + cp * st_ * sf, cp * cf - sp * st_ * sf, -ct * sf],
        [sp * sf - cp * st_ * cf, cp * sf + sp * st_ * cf, ct * cf],
    ])
    np.testing.assert_allclose(rotation_matrix([psi, theta, phi], "xyz"), R_212, atol=1e-15)


@no_deadline
@given(eta_away_from_gimbal_lock, orders)
def test_rotation_matrix_and_thrust_axis_are_those_of_the_quaternion(eta, order):
    R = to_matrix(quaternion_of(eta, order))
    np.testing.assert_allclose(rotation_matrix(eta, order), R, atol=1e-14)
    np.testing.assert_allclose(thrust_axis(eta, order), R[:, 2], atol=1e-14)


@no_deadline
@given(eta_away_from_gimbal_lock, orders)
def test_euler_angles_round_trip(eta, order):
    out = euler_of(quaternion_of(eta, order), order)
    wrapped = (out - eta + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


@no_deadline
@given(eta_away_from_gimbal_lock, rates, orders)
def test_W_eta_maps_euler_rates_to_the_body_rate_of_the_quaternion(eta, eta_dot, order):
    """Ω = W_η η̇ (2.7) must equal 2 q* ⊗ q̇ for q(t) = q(η + t η̇) (2.54)."""
    h = 1e-3
    q = [quaternion_of(eta + k * h * eta_dot, order) for k in (-2, -1, 1, 2)]
    q_dot = (q[0] - 8 * q[1] + 8 * q[2] - q[3]) / (12 * h)  # O(h⁴) central difference
    omega = 2 * qmul(qconj(quaternion_of(eta, order)), q_dot)
    np.testing.assert_allclose(omega[1:], body_rate(eta, eta_dot, order), atol=1e-8)


@no_deadline
@given(eta_away_from_gimbal_lock, rates, orders)
def test_W_gradient_is_the_derivative_of_W(eta, direction, order):
    expected = complex_step(lambda e: W_eta(e, order), eta, direction)
    got = np.einsum("kij,k->ij", W_eta_gradient(eta, order), direction)
    np.testing.assert_allclose(got, expected, atol=1e-13)


# -- inertia 𝕁(η) (2.23) -------------------------------------------------------------------


def test_inertia_zyx_is_thesis_2_23_with_J22_corrected():
    Jxx, Jyy, Jzz = 1.3, 2.1, 3.4
    theta, phi = -0.6, 0.9
    st_, ct, sf, cf = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    J_223 = np.array([
        [Jxx * st_**2 + Jyy * ct**2 * sf**2 + Jzz * ct**2 * cf**2, ct * cf * sf * (Jyy - Jzz),
         -Jxx * st_],
        # printed: Jyy C²θ + Jzz S²φ; W_ηᵀ J W_η gives Jyy C²φ + Jzz S²φ
        [ct * cf * sf * (Jyy - Jzz), Jyy * cf**2 + Jzz * sf**2, 0.0],
        [-Jxx * st_, 0.0, Jxx],
    ])
    np.testing.assert_allclose(inertia_eta([0.3, theta, phi], np.diag([Jxx, Jyy, Jzz]), "zyx"),
                               J_223, atol=1e-15)


@no_deadline
@given(eta_away_from_gimbal_lock, inertias(), orders)
def test_inertia_is_symmetric_positive_definite_away_from_gimbal_lock(eta, J, order):
    JJ = inertia_eta(eta, J, order)
    np.testing.assert_allclose(JJ, JJ.T, atol=1e-14)
    assert np.linalg.eigvalsh(JJ).min() > 0.0


@pytest.mark.parametrize("order", ORDERS)
def test_inertia_is_singular_at_gimbal_lock(order):
    JJ = inertia_eta([0.2, np.pi / 2, -0.3], np.diag([1.0, 2.0, 3.0]), order)
    assert abs(np.linalg.det(JJ)) < 1e-12


@no_deadline
@given(eta_away_from_gimbal_lock, rates, inertias(), orders)
def test_inertia_gradient_is_the_derivative_of_inertia(eta, direction, J, order):
    expected = complex_step(lambda e: inertia_eta(e, J, order), eta, direction)
    got = np.einsum("kij,k->ij", inertia_eta_gradient(eta, J, order), direction)
    np.testing.assert_allclose(got, expected, atol=1e-12)


# -- Coriolis C(η, η̇) -----------------------------------------------------------------------


@no_deadline
@given(eta_away_from_gimbal_lock, rates, inertias(), orders)
def test_J_dot_minus_2C_is_skew_symmetric(eta, eta_dot, J, order):
    J_dot = complex_step(lambda e: inertia_eta(e, J, order), eta, eta_dot)  # d𝕁/dt
    N = J_dot - 2.0 * coriolis(eta, eta_dot, J, order)
    scale = max(1.0, np.abs(J_dot).max())
    np.testing.assert_allclose(N + N.T, 0.0, atol=1e-12 * scale)


@no_deadline
@given(eta_away_from_gimbal_lock, rates, inertias(), orders)
def test_coriolis_is_euler_equations_pulled_back(eta, eta_dot, J, order):
    """C η̇ = W_ηᵀ (J Ẇ_η η̇ + Ω × J Ω), from τ_η = W_ηᵀ (J Ω̇ + Ω × J Ω), Ω = W_η η̇."""
    W = W_eta(eta, order)
    W_dot = complex_step(lambda e: W_eta(e, order), eta, eta_dot)
    omega = W @ eta_dot
    expected = W.T @ (J @ W_dot @ eta_dot + np.cross(omega, J @ omega))
    scale = max(1.0, np.abs(expected).max())
    np.testing.assert_allclose(coriolis(eta, eta_dot, J, order) @ eta_dot, expected,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(coriolis_vector(eta, eta_dot, J, order), expected,
                               atol=1e-12 * scale)


def test_coriolis_vanishes_at_rest_and_is_linear_in_the_rates():
    J = np.diag([1.0, 2.0, 3.0])
    eta, v = np.array([0.3, 0.4, -0.2]), np.array([0.5, -1.0, 2.0])
    for order in ORDERS:
        np.testing.assert_array_equal(coriolis(eta, np.zeros(3), J, order), 0.0)
        np.testing.assert_allclose(coriolis(eta, 3 * v, J, order),
                                   3 * coriolis(eta, v, J, order), atol=1e-14)


# -- model -------------------------------------------------------------------------------


@no_deadline
@given(eta_away_from_gimbal_lock, rates, rates, orders)
def test_input_change_realises_the_commanded_euler_accelerations(eta, eta_dot, accel, order):
    """τ_η = 𝕁 ũ + C η̇ gives η̈ = ũ: the decoupled form the chapter-4 laws presuppose."""
    model = EulerLagrangeModel(1.0, np.diag([0.177, 0.177, 0.354]), 9.8, order)
    x = make_el_state(eta=eta, eta_dot=eta_dot)
    tau_eta = model.generalized_torque_for(x, accel)
    np.testing.assert_allclose(model.derivative_generalized(x, 9.8, tau_eta)[ETA_DOT], accel,
                               atol=1e-9 * max(1.0, np.abs(accel).max()))
    tau = model.body_torque_for(x, accel)
    np.testing.assert_allclose(model.derivative(x, 9.8, tau)[ETA_DOT], accel, atol=1e-8)


@no_deadline
@given(eta_away_from_gimbal_lock, rates, orders)
def test_state_conversions_round_trip(eta, eta_dot, order):
    x = make_el_state([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], eta, eta_dot)
    back = from_quaternion_state(to_quaternion_state(x, order), order)
    wrapped = (back[ETA] - eta + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    np.testing.assert_allclose(back[ETA_DOT], eta_dot, atol=1e-7 * max(1.0, np.abs(eta_dot).max()))
    np.testing.assert_array_equal(back[:6], x[:6])


def test_conversion_refuses_gimbal_lock():
    q = quaternion_of([0.0, np.pi / 2, 0.0])
    with pytest.raises(ValueError, match="gimbal"):
        from_quaternion_state(make_state(attitude=q, body_rate=[0.1, 0.0, 0.0]))


def test_derivative_is_vectorised_over_leading_axes():
    rng = np.random.default_rng(7)
    model = EulerLagrangeModel(0.42, np.diag([2.24e-3, 2.99e-3, 4.80e-3]), 9.81)
    x = make_el_state(rng.normal(size=(4, 3)), rng.normal(size=(4, 3)),
                      rng.uniform(-1, 1, size=(4, 3)), rng.normal(size=(4, 3)))
    T = rng.uniform(3.0, 5.0, size=4)
    tau = rng.normal(scale=1e-2, size=(4, 3))
    batch = model.derivative(x, T, tau)
    for i in range(4):
        np.testing.assert_allclose(batch[i], model.derivative(x[i], T[i], tau[i]), rtol=1e-13,
                                   atol=1e-13)


# -- conservation and agreement with the quaternion model -----------------------------------


def torque_free_initial_states(order: str) -> np.ndarray:
    """Three tumbling states spinning mostly about body z (so |θ| stays < 90°)."""
    q = qnormalize(np.array([[1.0, 0.05, -0.1, 0.2], [1.0, -0.1, 0.05, 1.0],
                             [1.0, 0.1, 0.1, -0.5]]))
    omega = np.array([[0.2, -0.3, 2.0], [-0.4, 0.1, -1.5], [0.3, 0.3, 1.0]])
    return from_quaternion_state(make_state(np.zeros((3, 3)), attitude=q, body_rate=omega), order)


@pytest.mark.parametrize(("order", "dt"), [("xyz", 0.01), ("zyx", 0.02)])
def test_torque_free_rotational_energy_is_conserved(order, dt):
    J = np.diag([0.8, 1.1, 1.7])  # asymmetric
    model = EulerLagrangeModel(1.0, J, 9.81, order)
    x = torque_free_initial_states(order)
    E0 = model.rotational_energy(x)
    omega = to_quaternion_state(x, order)[:, 10:13]
    np.testing.assert_allclose(E0, 0.5 * np.einsum("ni,ij,nj->n", omega, J, omega), rtol=1e-13)
    worst_cos_theta = 1.0
    for _ in range(round(20.0 / dt)):
        x = rk4_step(model.derivative, x, dt, 0.0, np.zeros(3))
        worst_cos_theta = min(worst_cos_theta, np.cos(x[:, 7]).min())
    assert worst_cos_theta > 0.1, "the test left the region where the Euler angles are valid"
    drift = np.abs(model.rotational_energy(x) / E0 - 1.0).max()
    print(f"EL({order}) torque-free 20 s at dt = {dt:g} s: relative energy drift {drift:.1e}")
    assert drift < 1e-7, drift


def test_torque_free_quaternion_model_conserves_energy_and_angular_momentum():
    rng = np.random.default_rng(11)
    R = to_matrix(qnormalize(rng.normal(size=4)))
    J = R @ np.diag([1.0, 2.0, 3.0]) @ R.T  # asymmetric and not diagonal in body axes
    model = QuaternionModel(1.0, J, 9.81)
    x = make_state(np.zeros((4, 3)), attitude=qnormalize(rng.normal(size=(4, 4))),
                   body_rate=rng.normal(size=(4, 3)))
    E0, h0 = model.energy(x), model.angular_momentum_inertial(x)
    for _ in range(2000):  # 20 s at dt = 10 ms
        x = step_rigid_body(model, x, 0.0, np.zeros(3), 0.01)
    e_drift = np.abs(model.energy(x) / E0 - 1.0).max()
    h_drift = np.abs(model.angular_momentum_inertial(x) - h0).max() / np.abs(h0).max()
    print(f"quaternion torque-free 20 s at dt = 10 ms: energy drift {e_drift:.1e}, "
          f"angular momentum drift {h_drift:.1e}")
    assert e_drift < 1e-7
    assert h_drift < 1e-7


def test_quaternion_model_conservation_test_can_fail():
    """The same run with a constant torque must change the energy (the check has teeth)."""
    model = QuaternionModel(1.0, np.diag([1.0, 2.0, 3.0]), 9.81)
    x = make_state(body_rate=[0.1, 0.2, 0.3])
    E0 = model.energy(x)
    for _ in range(100):
        x = step_rigid_body(model, x, 0.0, np.array([0.0, 0.0, 0.1]), 0.01)
    assert abs(model.energy(x) / E0 - 1.0) > 1e-3


def wrench_history(t: float, m: float, g: float) -> tuple[float, np.ndarray]:
    """A smooth thrust and body-torque history, held over each step (ZOH)."""
    T = m * g * (1.0 + 0.2 * np.sin(1.3 * t))
    tau = 1e-3 * np.array([3.0 * np.sin(2.0 * t), -2.0 * np.cos(1.7 * t + 0.3), np.sin(0.9 * t)])
    return T, tau


@pytest.mark.slow
@pytest.mark.untimed  # seconds of CPU, no timing: make test's idle lane, not test-fast
@pytest.mark.parametrize(("order", "dt"), [("xyz", 1e-3), ("zyx", 5e-3)])
def test_euler_lagrange_and_quaternion_models_fly_the_same_trajectory(order, dt):
    m, g = 0.42, 9.81
    J = np.array([[2.24e-3, 1e-4, 0.0], [1e-4, 2.99e-3, 2e-4], [0.0, 2e-4, 4.80e-3]])
    el = EulerLagrangeModel(m, J, g, order)
    qm = QuaternionModel(m, J, g, "z")
    x_el = make_el_state(
        position=[[0.0, 0.0, 1.0], [1.0, -1.0, 2.0]],
        velocity=[[0.2, -0.1, 0.3], [0.0, 0.5, 0.0]],
        eta=[[0.3, -0.4, 0.5], [-1.0, 0.2, -0.3]],
        eta_dot=[[0.2, -0.1, 0.3], [0.5, 0.4, -0.6]],
    )
    x_q = to_quaternion_state(x_el, order)
    n = round(2.0 / dt)
    worst = 0.0
    for k in range(n):
        T, tau = wrench_history(k * dt, m, g)
        x_el = rk4_step(el.derivative, x_el, dt, T, tau)
        x_q = step_rigid_body(qm, x_q, T, tau, dt)
        if (k + 1) % 50:
            continue
        y = to_quaternion_state(x_el, order)
        sign = np.sign(np.sum(y[:, 6:10] * x_q[:, 6:10], axis=-1, keepdims=True))
        worst = max(worst, np.abs(y[:, :6] - x_q[:, :6]).max(),
                    np.abs(sign * y[:, 6:10] - x_q[:, 6:10]).max(),
                    np.abs(y[:, 10:13] - x_q[:, 10:13]).max())
    assert np.abs(x_el[:, 7]).max() < 1.4  # stayed away from θ = ±90°
    assert np.abs(x_q[:, 10:13]).max() > 0.5  # and actually rotated
    print(f"EL({order}) vs quaternion, 2 s at dt = {dt:g} s: max |Δ| = {worst:.2e}")
    assert worst < 1e-6, worst
