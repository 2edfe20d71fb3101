"""The slave's own box (design §8): clamp, braking for the walls, speed limits."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigFile
from common.control.box_guard import (
    GUARD_BOX,
    GUARD_SPEED,
    BoxGuard,
    box_v_to_r,
    distance_outside,
    guard_reference,
)
from common.control.envelope import Envelope
from common.maths.frames import vector_v_to_r
from common.models.params import QuadParams

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def guard() -> BoxGuard:
    cf = ConfigFile.load(ROOT / "configs" / "default.toml")
    p = QuadParams.from_section(cf.section("vehicle"))
    env = Envelope.from_section(p, cf.section("envelope"))
    ws = cf.section("workspace")
    return BoxGuard.from_workspace(ws.vector("lo_m", 3), ws.vector("hi_m", 3), env, 0.0)


def test_the_workspace_box_maps_to_r_and_shrinks_by_the_margins(guard) -> None:
    lo, hi = box_v_to_r([-4.0, 0.0, -4.0], [4.0, 3.0, 4.0])
    np.testing.assert_array_equal(lo, [-4.0, -4.0, 0.0])
    np.testing.assert_array_equal(hi, [4.0, 4.0, 3.0])
    corner = vector_v_to_r([4.0, 3.0, -4.0])  # a corner of V is a corner of the R box
    assert np.all((corner >= lo - 1e-12) & (corner <= hi + 1e-12))
    np.testing.assert_allclose(guard.lo_m, [-3.5, -3.5, 0.3])
    np.testing.assert_allclose(guard.hi_m, [3.5, 3.5, 2.5])
    assert guard.with_floor(0.0).lo_m[2] == 0.0 and guard.lo_m[2] == pytest.approx(0.3)


def test_a_reference_inside_and_slow_passes_through_as_the_same_floats(guard) -> None:
    rng = np.random.default_rng(1)
    # inside the box less its margins (floor 0.3 m, ceiling 2.5 m), clear of the braking
    xi = rng.uniform(-1.0, 1.0, (500, 3)) * np.array([1.0, 1.0, 0.8]) + np.array([0, 0, 1.4])
    v = rng.uniform(-0.5, 0.5, (500, 3))
    p, vel, flags = guard_reference(guard, xi, v)
    np.testing.assert_array_equal(p, xi)
    np.testing.assert_array_equal(vel, v)
    assert not flags.any()
    p1, v1, f1 = guard_reference(guard, xi[0], v[0])
    np.testing.assert_array_equal(p1, xi[0])
    np.testing.assert_array_equal(v1, v[0])
    assert f1 == 0


def test_an_outside_reference_is_clamped_and_cannot_move_outward(guard) -> None:
    p, v, flags = guard_reference(guard, [20.0, -30.0, -5.0], [10.0, -10.0, -10.0])
    np.testing.assert_allclose(p, [3.5, -3.5, 0.3])
    np.testing.assert_array_equal(v, [0.0, 0.0, 0.0])  # at each wall: no speed toward it
    assert flags == GUARD_BOX
    p, v, flags = guard_reference(guard, [20.0, 0.0, 1.0], [-10.0, 0.0, 0.0])
    assert p[0] == pytest.approx(3.5) and v[0] == -3.0  # inward is allowed, speed limited
    assert flags == GUARD_BOX | GUARD_SPEED


def test_the_speed_toward_a_wall_is_what_the_vehicle_can_stop_from(guard) -> None:
    d = np.array([0.0, 0.01, 0.5, 1.0, 1.7])
    xi = np.stack([guard.hi_m[0] - d, np.zeros(5), np.full(5, 1.5)], axis=1)
    v = np.tile([2.9, 0.0, 0.0], (5, 1))
    p, vel, flags = guard_reference(guard, xi, v)
    np.testing.assert_array_equal(p, xi)
    brake = np.sqrt(2.0 * guard.brake_accel_m_s2 * d)
    np.testing.assert_allclose(vel[:, 0], np.minimum(2.9, brake), rtol=1e-12)
    assert list(flags) == [GUARD_BOX] * 4 + [0]  # sqrt(2·2.5·1.7) = 2.92 > 2.9
    np.testing.assert_allclose(guard.braking_speed(d), brake)
    # away from the wall: untouched
    _, vel, flags = guard_reference(guard, xi, -v)
    np.testing.assert_array_equal(vel, -v)
    assert not flags.any()


def test_the_speed_limits(guard) -> None:
    xi = np.array([0.0, 0.0, 1.5])
    _, v, f = guard_reference(guard, xi, [2.4, 2.4, 0.0])  # 3.39 m/s horizontally
    assert math.hypot(v[0], v[1]) == pytest.approx(guard.speed_max_xy_m_s)
    assert v[0] == pytest.approx(v[1]) and f == GUARD_SPEED
    _, v, f = guard_reference(guard, xi, [0.0, 0.0, 2.0])
    assert v[2] == guard.speed_max_up_m_s and f == GUARD_SPEED
    _, v, f = guard_reference(guard, xi, [0.0, 0.0, -2.0])
    assert v[2] == -guard.speed_max_down_m_s and f == GUARD_SPEED


def test_one_reference_gives_the_vectorised_result(guard) -> None:
    rng = np.random.default_rng(2)
    X = rng.uniform(-8.0, 8.0, (3000, 3))
    V = rng.normal(scale=5.0, size=(3000, 3))
    V[::7] = 0.0
    X[::11, 2] = guard.hi_m[2]  # exactly at a wall
    batch = guard_reference(guard, X, V)
    for i in range(3000):
        one = guard_reference(guard, X[i], V[i])
        np.testing.assert_array_equal(one[0], batch[0][i])  # clamps: exact
        np.testing.assert_allclose(one[1], batch[1][i], rtol=1e-15, atol=1e-15)  # hypot
        assert one[2] == batch[2][i]


def test_guarded_references_stay_in_the_box_with_braking_for_any_input(guard) -> None:
    rng = np.random.default_rng(3)
    X = rng.normal(size=(5000, 3)) * 10.0 ** rng.uniform(-1, 4, (5000, 1))
    V = rng.normal(size=(5000, 3)) * 10.0 ** rng.uniform(-1, 3, (5000, 1))
    p, v, _ = guard_reference(guard, X, V)
    assert np.all((p >= guard.lo_m) & (p <= guard.hi_m))
    a2 = 2.0 * guard.brake_accel_m_s2
    assert np.all(v <= np.sqrt(a2 * (guard.hi_m - p)) + 1e-12)
    assert np.all(v >= -np.sqrt(a2 * (p - guard.lo_m)) - 1e-12)
    assert np.all(np.hypot(v[:, 0], v[:, 1]) <= guard.speed_max_xy_m_s * (1 + 1e-12))


def test_an_empty_box_is_refused_with_what_to_change() -> None:
    with pytest.raises(ValueError, match="box_margin_m"):
        BoxGuard(np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0, 0.5]), 2.5, 3.0, 1.5, 1.0)


def test_distance_outside_the_box() -> None:
    lo, hi = np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0])
    d = distance_outside([[0, 0, 1], [5, 0, 1], [5, -6, -1], [4, 4, 3]], lo, hi)
    np.testing.assert_allclose(d, [0.0, 1.0, math.sqrt(1 + 4 + 1), 0.0])
