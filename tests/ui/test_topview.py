"""The numpy top-view rasteriser: known positions land on known pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.control.workspace import Box, Workspace
from common.maths.quaternion import from_axis_angle
from master.ui.topview import (
    FLOOR_RGB,
    OBSTACLE_RGB,
    PHANTOM_RGB,
    VIRTUAL_RGB,
    WALL_RGB,
    TopViewScene,
    TopViewWindow,
    heading_xz,
    nice_length,
    render_background,
    render_top_view,
)

ROOM = Box(np.array([-4.0, 0.0, -4.0]), np.array([4.0, 3.0, 4.0]))
OBSTACLE = Box(np.array([1.0, 0.0, 1.0]), np.array([2.0, 1.5, 2.5]))
WS = Workspace(ROOM, (OBSTACLE,))
N = 200


def window() -> TopViewWindow:
    # margin 0: 8 m over 200 px → 25 px/m, centre (0, 0) at pixel 100
    return TopViewWindow.fitting(ROOM, N, margin=0.0)


def close(px: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> bool:
    return bool(np.all(np.abs(px.astype(int) - np.array(rgb)) <= tol))


def test_mapping_x_right_z_down() -> None:
    w = window()
    assert w.px_per_m == pytest.approx(25.0)
    np.testing.assert_allclose(w.to_pixel([0.0, 1.0, 0.0]), [100.0, 100.0])
    np.testing.assert_allclose(w.to_pixel([1.0, 9.0, -2.0]), [125.0, 50.0])  # y is ignored
    assert w.pixel_index([1.02, 0.0, -1.98]) == (50, 125)  # (row, col)


def test_drone_lands_on_its_pixel() -> None:
    w = window()
    p = np.array([1.02, 1.0, -1.98])  # pixel (row 50, col 125)
    img = render_top_view(w, WS, TopViewScene(p))
    assert img.shape == (N, N, 3) and img.dtype == np.uint8
    assert close(img[50, 125], VIRTUAL_RGB)
    # and nowhere near the mirrored positions
    assert not close(img[150, 125], VIRTUAL_RGB)  # z mirrored
    assert not close(img[50, 75], VIRTUAL_RGB)  # x mirrored


def test_phantom_is_drawn_translucent_orange() -> None:
    w = window()
    virtual = np.array([-2.0, 1.0, 2.0])
    phantom = np.array([2.02, 1.0, -3.02])  # col 150, row 24
    img = render_top_view(w, WS, TopViewScene(virtual, phantom_position=phantom))
    r, c = w.pixel_index(phantom)
    assert (r, c) == (24, 150)
    px = img[r, c].astype(int)
    expected = 0.6 * np.array(PHANTOM_RGB) + 0.4 * np.array(FLOOR_RGB)
    assert np.all(np.abs(px - expected) < 15), px
    assert px[0] > px[1] > px[2]  # orange


def test_heading_arrow_points_along_body_x() -> None:
    w = window()
    p = np.array([0.02, 1.0, 0.02])  # pixel (100, 100)
    # yaw 0: body +x → V +x → to the right of the drone
    img = render_top_view(w, WS, TopViewScene(p, virtual_attitude=np.array([1.0, 0, 0, 0])))
    rad = 0.22 * 25.0
    ahead = img[100, int(100 + rad + 5)]
    behind = img[100, int(100 - rad - 5)]
    assert close(ahead, tuple(int(0.7 * v) for v in VIRTUAL_RGB), 20)
    assert not close(behind, tuple(int(0.7 * v) for v in VIRTUAL_RGB), 40)
    # yaw +90° about y (up): body +x → V −z → up the image (smaller row)
    q = from_axis_angle([0.0, 1.0, 0.0], math.pi / 2)
    np.testing.assert_allclose(heading_xz(q), [0.0, -1.0], atol=1e-12)
    img = render_top_view(w, WS, TopViewScene(p, virtual_attitude=q))
    assert close(img[int(100 - rad - 5), 100], tuple(int(0.7 * v) for v in VIRTUAL_RGB), 20)


def test_phantom_heading_arrow() -> None:
    w = window()
    virtual = np.array([-3.0, 1.0, -3.0])
    phantom = np.array([0.02, 1.0, 0.02])
    q = from_axis_angle([0.0, 1.0, 0.0], -math.pi / 2)  # body +x → V +z → down the image
    img = render_top_view(w, WS, TopViewScene(virtual, phantom_position=phantom,
                                              phantom_attitude=q))
    rad = 0.22 * 1.25 * 25.0
    px = img[int(100 + rad + 6), 100].astype(int)
    arrow = 0.7 * np.array(PHANTOM_RGB)
    assert np.all(np.abs(px - arrow) < 25), px


def test_walls_obstacles_and_scale() -> None:
    w = TopViewWindow.fitting(ROOM, N)  # default margin: walls inside the image
    bg = render_background(w, WS)
    c0, r0 = w.to_pixel(ROOM.lo)
    _, r1 = w.to_pixel(ROOM.hi)
    assert close(bg[int((r0 + r1) / 2), round(c0)], WALL_RGB, 20)  # west wall x = lo
    oc = w.to_pixel(OBSTACLE.center)
    assert close(bg[int(oc[1]), int(oc[0])], OBSTACLE_RGB, 40)
    assert nice_length(2.7) == 2.0 and nice_length(0.9) == 0.5 and nice_length(5.0) == 5.0


def test_following_window_keeps_drone_centred() -> None:
    p = np.array([3.1, 1.0, -2.4])
    w = TopViewWindow.following(p, 3.0, 240)
    np.testing.assert_allclose(w.to_pixel(p), [120.0, 120.0])
    img = render_top_view(w, WS, TopViewScene(p))
    assert close(img[120, 120], VIRTUAL_RGB)
