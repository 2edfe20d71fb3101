"""(4.91)–(4.92) exact for a point mass; (4.98), (4.106)–(4.107) exact about a fixed axis."""

import numpy as np
import pytest

from common.control.predictors.euler_lagrange import EulerLagrangePredictor
from common.control.predictors.quaternion import AttitudePredictor, TranslationPredictor
from common.maths.quaternion import from_axis_angle, qmul
from common.models.quaternion_model import QuaternionModel
from common.sim.integrators import step_rigid_body


def test_translation_predictor_is_exact_for_a_point_mass():
    rng = np.random.default_rng(1)
    m, g, dt, n = 0.42, 9.81, 0.01, 30
    F_u = rng.normal(size=(n, 3)) + m * g * np.array([0, 0, 1.0])   # oldest … newest
    xi0, v0 = rng.normal(size=3), rng.normal(size=3)
    xi, v = xi0.copy(), v0.copy()
    for F in F_u:                                                   # exact ZOH point mass
        a = F / m - np.array([0, 0, g])
        xi, v = xi + v * dt + 0.5 * a * dt * dt, v + a * dt
    pred = TranslationPredictor(dt, n * dt, m, g)
    xp, vp = pred.predict(xi0[None], v0[None], F_u[::-1, None, :])
    np.testing.assert_allclose(xp[0], xi, atol=1e-12)
    np.testing.assert_allclose(vp[0], v, atol=1e-12)


@pytest.mark.parametrize("composition", ["thesis", "body"])
def test_attitude_predictor_is_exact_about_a_principal_axis(composition):
    J = np.diag([12.0, 9.0, 9.0])
    model = QuaternionModel(1.0, J, 0.0)
    dt, n = 0.001, 200
    x = np.zeros(13)
    x[6:10] = from_axis_angle([1.0, 0, 0], 0.4)
    x[10:13] = [0.3, 0, 0]
    taus = np.linspace(0.5, -1.0, n)[:, None] * np.array([1.0, 0, 0])
    x0 = x.copy()
    for tau in taus:
        x = step_rigid_body(model, x, 0.0, tau, dt)
    pred = AttitudePredictor(dt, n * dt, J, composition)
    q_pre, w_pre = pred.predict(x0[None, 6:10], x0[None, 10:13], taus[::-1, None, :])
    np.testing.assert_allclose(w_pre[0], x[10:13], atol=1e-9)
    np.testing.assert_allclose(q_pre[0], x[6:10], atol=1e-8)


def test_attitude_compositions_differ_off_axis_and_body_is_first_order_right():
    J = np.eye(3)
    q = from_axis_angle([0, 0, 1.0], 2.0)
    w = np.array([[0.5, 0.0, 0.0]])
    zero = np.zeros((10, 1, 3))
    body = AttitudePredictor(0.01, 0.1, J, "body").predict(q[None], w, zero)[0]
    thesis = AttitudePredictor(0.01, 0.1, J, "thesis").predict(q[None], w, zero)[0]
    exact = qmul(q, from_axis_angle([1.0, 0, 0], 0.05))
    np.testing.assert_allclose(body[0], exact, atol=1e-12)
    assert np.abs(thesis[0] - exact).max() > 1e-3


def test_euler_lagrange_predictor_altitude_channel_is_lemma_1():
    dt, n = 0.01, 40
    pred = EulerLagrangePredictor(dt, n * dt, n * dt, mass_kg=2.0)
    x = np.zeros((1, 12))
    x[0, 2], x[0, 8] = 13.0, -0.5
    u = np.zeros((n, 1, 4))
    u[:, 0, 0] = 1.0                     # r1 = 1 N for the whole window
    out = pred.predict(x, u)[0]
    h = n * dt
    assert out[8] == pytest.approx(-0.5 + h / 2.0)
    assert out[2] == pytest.approx(13.0 - 0.5 * h + 0.5 * h * h / 2.0)
