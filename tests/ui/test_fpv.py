"""The first-person camera: at the drone, along its heading, rolling and pitching with it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.maths.quaternion import from_axis_angle, qmul
from master.ui.fpv import (
    EYE_BODY_M,
    boresight_segments,
    first_person_pose,
    horizon_elevation_deg,
    ring_segments,
)
from master.ui.page import CAMERA_MODES

P = np.array([1.0, 1.5, -0.5])


def test_level_drone_looks_along_its_heading_with_the_world_up() -> None:
    yaw = math.radians(90.0)  # about y_v (up): body +x turns to −z_v
    pose = first_person_pose(P, from_axis_angle([0, 1, 0], yaw))
    fwd = pose.look_at - pose.eye
    assert fwd == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    assert pose.up == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert pose.eye == pytest.approx(P + np.array([0.0, EYE_BODY_M[1], -EYE_BODY_M[0]]),
                                     abs=1e-12)


def test_the_view_rolls_and_pitches_with_the_drone() -> None:
    roll = math.radians(20.0)   # about body x (i)
    pitch = math.radians(-15.0)  # about body z (k): negative θ = nose down (3.3)
    q = qmul(from_axis_angle([0, 0, 1], pitch), from_axis_angle([1, 0, 0], roll))
    pose = first_person_pose(P, q)
    fwd = (pose.look_at - pose.eye) / np.linalg.norm(pose.look_at - pose.eye)
    assert math.degrees(math.asin(fwd[1])) == pytest.approx(-15.0, abs=1e-9)  # nose down
    assert horizon_elevation_deg(q) == pytest.approx(15.0, abs=1e-9)  # horizon above centre
    # the up vector leans sideways by the roll (its angle to the world up)
    assert math.degrees(math.acos(pose.up[1])) == pytest.approx(
        math.degrees(math.acos(math.cos(roll) * math.cos(pitch))), abs=1e-9)
    assert abs(pose.up[2]) > 0.3


def test_horizon_ring_is_at_eye_height_and_the_ladder_above_and_below() -> None:
    ring = ring_segments(60.0)
    assert np.allclose(ring[..., 1], 0.0)
    assert np.allclose(np.linalg.norm(ring[..., [0, 2]], axis=-1), 60.0)
    up10 = ring_segments(60.0, 10.0, dashed=True)
    assert np.allclose(np.degrees(np.arctan2(up10[..., 1], np.hypot(up10[..., 0],
                                                                     up10[..., 2]))), 10.0)
    assert len(up10) == len(ring) // 2
    w = boresight_segments(2.0)
    assert np.allclose(w[..., 0], 2.0) and w.shape[1:] == (2, 3)


def test_first_person_is_a_camera_mode_and_chase_stays_the_first() -> None:
    keys = list(CAMERA_MODES)
    assert keys[0] == "chase" and "fpv" in keys


def test_ladder_rungs_stay_above_the_ground_at_any_height() -> None:
    from master.ui.fpv import LADDER_DISTANCE_M, ladder_distance_m, ladder_rung_segments

    for h in (0.05, 0.5, 1.5, 2.8):
        d = ladder_distance_m(h)
        low = ladder_rung_segments(-20.0, d)
        assert np.all(low[..., 1] > -h) or d == 0.3, (h, d)
        assert 0.3 <= d <= LADDER_DISTANCE_M
    up = ladder_rung_segments(10.0, 1.0)
    bars = up[up[:, 0, 1] == up[:, 1, 1]]
    assert np.allclose(bars[..., 1], math.tan(math.radians(10.0)))
    assert np.all(np.abs(bars[..., 2]) > 0)  # a gap in the middle for the boresight


class _FakeHandle:
    def __init__(self, scene: _FakeScene, name: str) -> None:
        self.scene, self.name, self.visible = scene, name, True
        self.position = self.wxyz = self.scale = None

    def remove(self) -> None:
        self.scene.nodes.remove(self.name)


class _FakeScene:
    def __init__(self) -> None:
        self.nodes: list[str] = []

    def _add(self, name: str, *_a: object, **k: object) -> _FakeHandle:
        self.nodes.append(name)
        h = _FakeHandle(self, name)
        h.visible = bool(k.get("visible", True))
        return h

    add_frame = add_line_segments = add_cylinder = _add


def test_a_phantom_at_the_eye_is_hidden_in_first_person_and_comes_back() -> None:
    from types import SimpleNamespace

    from master.ui.fpv import FirstPersonHud

    scene = _FakeScene()
    hud = FirstPersonHud(SimpleNamespace(scene=scene))
    hud.show(True)
    assert "/trails/virtual" in scene.nodes            # own trail hidden in this tab
    eye = np.array([1.0, 1.5, 0.0])
    hud.hide_near(eye, {"/phantom": eye + np.array([0.05, 0, 0]), "/predicted": None})
    assert scene.nodes.count("/phantom") == 1 and "/predicted" not in scene.nodes
    hud.hide_near(eye, {"/phantom": eye + np.array([0.7, 0, 0])})  # between the two: unchanged
    assert scene.nodes.count("/phantom") == 1
    hud.hide_near(eye, {"/phantom": eye + np.array([1.0, 0, 0])})
    assert "/phantom" not in scene.nodes
    hud.hide_near(eye, {"/phantom": eye})
    hud.show(False)                                    # leaving first person: all back
    assert "/phantom" not in scene.nodes and "/trails/virtual" not in scene.nodes
