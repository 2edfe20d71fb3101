"""Closed-loop behaviour of the slave controller (3.13)–(3.16) on the emulated drone.

The emulated drone is the quaternion model with rotors (priority mixer, 20 ms lag)
and the controller sampled at 500 Hz, RK4 at 1 ms (common.sim.emulated_drone). The
references come from the virtual frame V (y_v up) and are mapped with q_r←v.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigFile
from common.control.quaternion_feedback import QuaternionGains
from common.maths.frames import UP_R, attitude_v_to_r, vector_v_to_r
from common.maths.quaternion import (
    from_axis_angle,
    qconj,
    qmul,
    qrotate,
    to_rotation_vector,
    twist_about,
)
from common.models.params import QuadParams
from common.models.state import make_state
from common.sim import kernels as kern
from common.sim.batch import simulate_batch
from common.sim.emulated_drone import EmulatedDrone

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "default.toml"


@pytest.fixture(scope="module")
def vehicle() -> tuple[QuadParams, QuaternionGains]:
    cf = ConfigFile.load(CONFIG)
    return (QuadParams.from_section(cf.section("vehicle")),
            QuaternionGains.from_section(cf.section("controller.slave")))


def angle_between(q: np.ndarray, p: np.ndarray) -> float:
    """Rotation angle of p* ⊗ q (short way), rad."""
    return float(np.linalg.norm(to_rotation_vector(qmul(qconj(p), q))))


def fly(params: QuadParams, gains: QuaternionGains, X0: np.ndarray,
        ref: tuple[np.ndarray, np.ndarray, np.ndarray], duration_s: float) -> np.ndarray:
    """Final states of emulated drones started from the rows of X0.

    One EmulatedDrone per start when the numba kernels are there (≈ 1 µs per substep);
    the vectorised numpy batch otherwise, which tests/sim shows to be the same closed
    loop (a per-vehicle numpy loop would take minutes).
    """
    if kern.HAVE_NUMBA:
        finals = []
        for x0 in X0:
            drone = EmulatedDrone(params, gains, dt_s=1e-3, control_rate_hz=500.0, state=x0)
            drone.set_reference(*ref)
            drone.advance(duration_s)
            finals.append(drone.state)
        return np.array(finals)
    return simulate_batch(params, gains, X0, ref, duration_s, backend="numpy").final


def test_slave_controller_brings_drone_to_reference_from_20_random_states(vehicle) -> None:
    params, gains = vehicle
    rng = np.random.default_rng(2024)
    n = 20
    X0 = np.empty((n, 13))
    tilts = np.empty(n)
    for i in range(n):
        yaw = rng.uniform(-np.pi, np.pi)
        tilts[i] = np.deg2rad(80.0) * rng.uniform() ** 0.3  # biased toward large tilts
        tilt_axis = np.array([*rng.normal(size=2), 0.0])
        q = qmul(from_axis_angle(UP_R, yaw), from_axis_angle(tilt_axis, tilts[i]))
        X0[i] = make_state(rng.uniform(-2.0, 2.0, 3), rng.uniform(-1.0, 1.0, 3), q,
                           rng.uniform(-2.0, 2.0, 3))
    assert np.rad2deg(tilts.max()) > 75.0
    # Virtual reference: 1.5 m up (y_v), yaw 0.7 rad about y_v, plus a tilt of the
    # virtual drone that the yaw extraction (twist about y_v) must ignore.
    xi_v = np.array([0.5, 1.5, -0.3])
    q_v = qmul(from_axis_angle([0.0, 1.0, 0.0], 0.7), from_axis_angle([1.0, 0.0, 0.3], 0.25))
    final = fly(params, gains, X0, (xi_v, np.zeros(3), q_v), duration_s=10.0)

    xi_r = vector_v_to_r(xi_v)
    np.testing.assert_allclose(xi_r, [-0.3, 0.5, 1.5], atol=1e-15)  # e_y,v (up) → e_z,r
    q_psi_r = attitude_v_to_r(from_axis_angle([0.0, 1.0, 0.0], 0.7))
    for x in final:
        assert np.linalg.norm(x[0:3] - xi_r) < 0.05
        assert np.linalg.norm(x[3:6]) < 0.05
        assert angle_between(twist_about(x[6:10], UP_R), q_psi_r) < np.deg2rad(1.0)
        body_up = qrotate(x[6:10], UP_R)
        assert body_up[2] > np.cos(np.deg2rad(1.0))


def test_slave_controller_tracks_a_moving_virtual_reference_with_the_expected_lag(
        vehicle) -> None:
    """Circle of radius r at ω in the virtual horizontal plane (x_v, z_v) at y_v = 1.5 m,
    ξ̇_v fed forward, virtual yaw ramping at ψ̇. With (3.13) and no acceleration
    feed-forward the steady radial error is m r ω²/k_pt; with (3.15) and Ω_ref = 0 the
    steady yaw lag is k_da ψ̇/k_pa (ln q_e = θ/2 → −k_pa θ − k_da ψ̇ = 0)."""
    params, gains = vehicle
    r, w, yaw_rate = 1.0, 0.5, 0.3
    drone = EmulatedDrone(params, gains, dt_s=1e-3, control_rate_hz=500.0,
                          state=make_state([0.0, 1.0, 1.5]))
    pos_err, yaw_err = [], []
    for k in range(5000):  # 10 s in 2 ms control periods
        t = 2e-3 * k
        xi_v = np.array([r * np.cos(w * t), 1.5, r * np.sin(w * t)])
        xi_dot_v = np.array([-r * w * np.sin(w * t), 0.0, r * w * np.cos(w * t)])
        yaw_v = from_axis_angle([0.0, 1.0, 0.0], yaw_rate * t)
        drone.set_reference(xi_v, xi_dot_v, qmul(yaw_v, from_axis_angle([1.0, 0.0, 0.0], 0.2)))
        drone.step(2)
        if t > 5.0:
            x = drone.state
            pos_err.append(np.linalg.norm(x[0:3] - vector_v_to_r(xi_v)))
            yaw_err.append(angle_between(twist_about(x[6:10], UP_R), attitude_v_to_r(yaw_v)))
    k_pt = gains.K_pt[0, 0]
    assert gains.K_pt[1, 1] == k_pt  # the horizontal gains the estimate assumes
    expected_pos = params.mass_kg * r * w**2 / k_pt
    expected_yaw = gains.K_da[2, 2] * yaw_rate / gains.K_pa[2, 2]
    assert np.max(pos_err) == pytest.approx(expected_pos, rel=0.1)
    assert np.min(pos_err) == pytest.approx(expected_pos, rel=0.1)
    assert np.max(yaw_err) == pytest.approx(expected_yaw, rel=0.1)
    assert np.min(yaw_err) == pytest.approx(expected_yaw, rel=0.1)


def test_slave_controller_rights_an_upside_down_drone(vehicle) -> None:
    """Body up exactly along −z_r: F_u is antiparallel to it and (3.14) takes its
    half-turn branch; the drone turns over and climbs back to the reference."""
    params, gains = vehicle
    drone = EmulatedDrone(params, gains, state=make_state(
        [0.0, 0.0, 5.0], attitude=from_axis_angle([1.0, 0.0, 0.0], np.pi)))
    z_min = np.inf
    for _ in range(50):
        drone.advance(0.1)
        z_min = min(z_min, drone.state[2])
    x = drone.state
    assert np.linalg.norm(x[0:3] - [0.0, 0.0, 5.0]) < 0.01
    assert qrotate(x[6:10], UP_R)[2] > np.cos(np.deg2rad(1.0))
    assert 5.0 - z_min < 1.5  # it falls while turning over, but not far
