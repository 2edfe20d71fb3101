"""The workspace box (3.9): clamp the position, zero only the outward velocity."""

from __future__ import annotations

import numpy as np

from common.control.workspace import Box, Workspace

W = Workspace(Box(np.array([-4.0, 0.0, -4.0]), np.array([4.0, 3.0, 4.0])))


def test_inside_the_box_nothing_changes() -> None:
    p, v = W.clamp(np.array([1.0, 1.5, -2.0]), np.array([0.3, -0.2, 0.1]))
    assert p.tolist() == [1.0, 1.5, -2.0] and v.tolist() == [0.3, -0.2, 0.1]


def test_outside_a_face_the_position_is_clamped_and_the_outward_velocity_zeroed() -> None:
    p, v = W.clamp(np.array([5.0, -0.1, -4.5]), np.array([1.0, -2.0, -0.5]))
    assert p.tolist() == [4.0, 0.0, -4.0]
    assert v.tolist() == [0.0, 0.0, 0.0]


def test_on_a_face_the_inward_velocity_is_kept() -> None:
    p, v = W.clamp(np.array([4.0, 0.0, 0.0]), np.array([-1.0, 0.5, 0.2]))
    assert p.tolist() == [4.0, 0.0, 0.0]
    assert v.tolist() == [-1.0, 0.5, 0.2]
    _, v = W.clamp(np.array([4.0, 3.0, 0.0]), np.array([1.0, 0.5, 0.2]))
    assert v.tolist() == [0.0, 0.0, 0.2]


def test_clamp_state_works_in_place_and_names_the_faces_it_acted_on() -> None:
    from common.control.workspace import (
        FACE_CEILING,
        FACE_FLOOR,
        FACE_X_HI,
        FACE_Z_LO,
        FACES_WALLS,
    )

    x = [5.0, -0.1, -4.5, 1.0, -2.0, -0.5, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3]
    faces = W.clamp_state(x)
    assert x[0:6] == [4.0, 0.0, -4.0, 0.0, 0.0, 0.0] and x[6:] == [1.0, 0, 0, 0, 0.1, 0.2, 0.3]
    assert faces == FACE_X_HI | FACE_FLOOR | FACE_Z_LO
    assert faces & FACES_WALLS and not FACE_FLOOR & FACES_WALLS
    # resting on the floor, or leaving a face: nothing done, nothing reported
    x = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] + [0.0] * 7
    assert W.clamp_state(x) == 0
    x = [4.0, 3.0, 0.0, -1.0, -0.5, 0.0] + [0.0] * 7
    assert W.clamp_state(x) == 0 and x[3:5] == [-1.0, -0.5]
    x = [0.0, 3.2, 0.0, 0.0, 0.7, 0.0] + [0.0] * 7
    assert W.clamp_state(x) == FACE_CEILING and x[1] == 3.0 and x[4] == 0.0
