"""Reference shaping (slave/reference.py) and ground contact (slave/plant.py): pure parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.link import Mode, Reference
from common.maths.frames import attitude_v_to_r, vector_v_to_r
from common.maths.quaternion import IDENTITY, canonical, from_axis_angle, qmul
from slave.modes import ModeConfig, ModeState
from slave.plant import ground_contact, rest_on_ground
from slave.reference import (
    LANDING_UNDERSHOOT_M,
    ReferenceShaper,
    RefR,
    map_reference,
    rate_limit,
    takeoff_target,
    takeoff_target_velocity,
    to_virtual,
)

CFG = ModeConfig()


def test_map_reference_matches_frames() -> None:
    q_vpsi = from_axis_angle((0, 1, 0), 0.7)  # a yaw about y_v
    ref = Reference((0.3, 1.1, -0.4), (0.1, -0.2, 0.3), IDENTITY, q_vpsi)
    r = map_reference(ref)
    np.testing.assert_allclose(r.xi, vector_v_to_r(ref.xi_v), atol=1e-15)
    np.testing.assert_allclose(r.xi_dot, vector_v_to_r(ref.xi_dot_v), atol=1e-15)
    np.testing.assert_allclose(r.q_psi, canonical(attitude_v_to_r(q_vpsi)), atol=1e-15)
    np.testing.assert_allclose(r.q_psi, from_axis_angle((0, 0, 1), 0.7), atol=1e-15)
    xi_v, xi_dot_v, q_v = to_virtual(r)
    np.testing.assert_allclose(xi_v, ref.xi_v, atol=1e-15)
    np.testing.assert_allclose(xi_dot_v, ref.xi_dot_v, atol=1e-15)
    np.testing.assert_allclose(canonical(q_v), q_vpsi, atol=1e-15)


def test_rate_limit() -> None:
    np.testing.assert_allclose(rate_limit((0, 0, 0), (3, 4, 0), 1.0), (0.6, 0.8, 0))
    np.testing.assert_allclose(rate_limit((0, 0, 0), (0.3, 0.4, 0), 1.0), (0.3, 0.4, 0))


def test_takeoff_target_at_least_takeoff_altitude() -> None:
    low = RefR(np.array([1.0, 2.0, 0.2]), np.zeros(3), IDENTITY)
    np.testing.assert_allclose(takeoff_target(CFG, low, (0, 0, 0)), (1, 2, 1.0))
    high = RefR(np.array([1.0, 2.0, 2.5]), np.zeros(3), IDENTITY)
    np.testing.assert_allclose(takeoff_target(CFG, high, (0, 0, 0)), (1, 2, 2.5))
    np.testing.assert_allclose(takeoff_target(CFG, None, (4, 5, 0)), (4, 5, 1.0))


def test_takeoff_reference_is_rate_limited_and_reaches_target() -> None:
    sh = ReferenceShaper(CFG)
    ms = ModeState(mode=Mode.TAKEOFF, entered_s=0.0, anchor_r=(0.0, 0.0, 0.0))
    virtual = RefR(np.array([0.0, 0.0, 1.5]), np.zeros(3), IDENTITY)
    dt, t = 0.002, 0.0
    r = sh.update(ms, virtual, (0, 0, 0), t, dt)
    assert r is not None
    assert r.xi[2] == pytest.approx(CFG.takeoff_speed_m_s * dt)
    assert r.xi_dot[2] == pytest.approx(CFG.takeoff_speed_m_s)
    assert not sh.at_target((0, 0, 0))
    for _ in range(round(1.5 / CFG.takeoff_speed_m_s / dt) + 2):
        t += dt
        r = sh.update(ms, virtual, (0, 0, 0), t, dt)
    assert r is not None
    np.testing.assert_allclose(r.xi, (0, 0, 1.5))
    np.testing.assert_allclose(r.xi_dot, 0, atol=1e-9)
    assert not sh.at_target((0, 0, 1.0))       # the vehicle is still far
    assert sh.at_target((0.05, 0.0, 1.45))      # within the capture radius


def test_takeoff_catches_a_virtual_drone_that_climbs_and_moves_faster_than_the_closing_speed(
) -> None:
    """The virtual drone climbs at 1 m/s to 1.5 m and then flies off at 1.2 m/s, both
    faster than the 0.5 m/s take-off speed: the shaped point still reaches it (the
    point carries the target's velocity and closes the gap at the take-off speed)."""
    sh = ReferenceShaper(CFG)
    ms = ModeState(mode=Mode.TAKEOFF, entered_s=0.0, anchor_r=(0.0, 0.0, 0.0))
    dt, t = 0.002, 0.0
    caught_at = None
    for k in range(round(8.0 / dt)):
        t = k * dt
        z, vz = (t, 1.0) if t < 1.5 else (1.5, 0.0)
        x, vx = (0.0, 0.0) if t < 1.5 else (1.2 * (t - 1.5), 1.2)
        virtual = RefR(np.array([x, 0.0, z]), np.array([vx, 0.0, vz]), IDENTITY)
        r = sh.update(ms, virtual, (0, 0, 0), t, dt)
        assert r is not None
        gap_speed = float(np.linalg.norm(r.xi_dot - takeoff_target_velocity(CFG, virtual)))
        assert gap_speed <= CFG.takeoff_speed_m_s + 1e-6  # no step: closing speed bounded
        if caught_at is None and sh.at_target(r.xi):
            caught_at = t
    assert caught_at is not None and caught_at < 6.0, caught_at


def test_hold_and_landing_references() -> None:
    sh = ReferenceShaper(CFG)
    yaw = from_axis_angle((0, 0, 1), 0.5)
    virtual = RefR(np.array([1.0, 1.0, 1.0]), np.zeros(3), yaw)
    sh.update(ModeState(mode=Mode.FLYING), virtual, (1, 1, 1), 0.0, 0.002)
    hold = sh.update(ModeState(mode=Mode.HOLD, anchor_r=(0.9, 1.1, 1.2)), None, (0, 0, 0),
                     0.1, 0.002)
    assert hold is not None
    np.testing.assert_allclose(hold.xi, (0.9, 1.1, 1.2))
    np.testing.assert_allclose(hold.xi_dot, 0)
    np.testing.assert_allclose(hold.q_psi, yaw)  # the yaw is kept
    land = ModeState(mode=Mode.LANDING, entered_s=10.0, anchor_r=(0.9, 1.1, 1.2))
    r = sh.update(land, None, (0, 0, 0), 11.0, 0.002)
    assert r is not None
    assert r.xi[2] == pytest.approx(1.2 - CFG.landing_speed_m_s)
    assert r.xi_dot[2] == pytest.approx(-CFG.landing_speed_m_s)
    np.testing.assert_allclose(r.xi[:2], (0.9, 1.1))
    r = sh.update(land, None, (0, 0, 0), 20.0, 0.002)
    assert r is not None
    assert r.xi[2] == pytest.approx(CFG.ground_z_m - LANDING_UNDERSHOOT_M)
    assert r.xi_dot[2] == 0.0
    assert sh.update(ModeState(mode=Mode.LANDED), None, (0, 0, 0), 21.0, 0.002) is None
    assert sh.update(ModeState(mode=Mode.ARMED), None, (0, 0, 0), 21.0, 0.002) is None


def _state(z: float, vz: float, tilt: float = 0.0) -> np.ndarray:
    q = from_axis_angle((1, 0, 0), tilt)
    q = qmul(from_axis_angle((0, 0, 1), 0.4), q)
    return np.concatenate(([0.5, 0.2, z], [0.3, -0.1, vz], q, [0.1, 0.2, 0.3]))


def test_ground_contact() -> None:
    above = _state(0.1, -1.0)
    x, touched = ground_contact(above, 0.0, 1.0, 4.0)
    assert not touched and x is above
    # below the floor with little thrust: on the floor, still, level, yaw kept
    x, touched = ground_contact(_state(-0.01, -1.0, tilt=0.2), 0.0, 1.0, 4.0)
    assert touched and x[2] == 0.0
    np.testing.assert_allclose(x[3:6], 0)
    np.testing.assert_allclose(x[10:13], 0)
    np.testing.assert_allclose(x[6:10], from_axis_angle((0, 0, 1), 0.4), atol=1e-12)
    # below the floor with thrust above the weight: only the downward velocity is cut
    x, touched = ground_contact(_state(-0.01, -1.0), 0.0, 5.0, 4.0)
    assert touched and x[2] == 0.0 and x[5] == 0.0 and x[3] == pytest.approx(0.3)
    x, _ = ground_contact(_state(-0.01, 0.5), 0.0, 5.0, 4.0)
    assert x[5] == 0.5  # climbing away is allowed
    r = rest_on_ground(_state(0.02, -0.1, tilt=0.1), 0.0)
    assert r[2] == 0.0 and math.isclose(float(np.linalg.norm(r[6:10])), 1.0)
