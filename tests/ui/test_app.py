"""OperatorUI without a browser: serving, scene tree, publish cost, clicks, process mode."""

from __future__ import annotations

import re
import socket
import time
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest

from common.control.workspace import Box, Workspace
from master.ui import CommandQueue, OperatorUI, UiConfig, UiSnapshot
from master.ui.page import OperatorPage, floor_hit

WS = Workspace(Box(np.array([-4.0, 0.0, -4.0]), np.array([4.0, 3.0, 4.0])),
               (Box(np.array([1.0, 0.0, 1.0]), np.array([2.0, 1.5, 2.5])),))


@pytest.fixture
def ui() -> tuple[OperatorPage, CommandQueue]:
    """The page in this process, so the tests can look at its scene tree."""
    cmds = CommandQueue()
    front = OperatorUI(UiConfig(port=0, render_hz=60.0, image_hz=20.0, separate_process=False),
                       WS, cmds)
    front.start()
    yield front.page, cmds
    front.stop()


def snap(t: float, phantom: bool = True) -> UiSnapshot:
    return UiSnapshot(t_s=t, virtual_position=[1.0, 1.2, -0.5], rotor_speeds=[270.0] * 4,
                      phantom_position=[0.8, 1.1, -0.4] if phantom else None,
                      phantom_attitude=[1.0, 0.0, 0.0, 0.0] if phantom else None,
                      link={"state": "up", "rtt_ms": 20.0, "loss": 0.0}, slave_mode="flying")


def test_serves_the_page_on_the_reported_port(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, _ = ui
    m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)", page.url)
    assert m and int(m.group(1)) > 0
    with urllib.request.urlopen(page.url, timeout=5) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()


def test_reports_the_real_port_when_the_requested_one_is_taken() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        page = OperatorUI(UiConfig(port=taken, separate_process=False), WS, lambda c: None)
        try:
            url = page.start()
            port = int(url.rsplit(":", 1)[1])
            assert port != taken
            with urllib.request.urlopen(url, timeout=5) as r:
                assert r.status == 200
        finally:
            page.stop()


def test_scene_tree_has_drone_phantom_and_workspace(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, _ = ui
    scene = page.server.scene
    for name in ("/workspace/floor", "/workspace/walls", "/workspace/obstacle_0", "/virtual",
                 "/virtual/rotor_1", "/virtual/rotor_4", "/virtual/nose", "/phantom",
                 "/phantom/ellipsoid", "/trails/virtual", "/trails/phantom", "/target"):
        assert scene.get_handle_by_name(name) is not None, name


def test_render_thread_draws_the_latest_snapshot(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, _ = ui
    scene = page.server.scene
    page.publish(snap(0.0, phantom=False))
    deadline = time.monotonic() + 5.0
    while page.stats().snapshots_seen < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not scene.get_handle_by_name("/phantom").visible  # no state report yet
    page.publish(snap(0.1))
    while page.stats().snapshots_seen < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    ph = scene.get_handle_by_name("/phantom")
    assert ph.visible
    np.testing.assert_allclose(ph.position, [0.8, 1.1, -0.4])
    np.testing.assert_allclose(scene.get_handle_by_name("/virtual").position, [1.0, 1.2, -0.5])
    r1 = scene.get_handle_by_name("/virtual/rotor_1").wxyz.copy()
    time.sleep(0.1)
    assert not np.allclose(scene.get_handle_by_name("/virtual/rotor_1").wxyz, r1)  # spinning


def test_predicted_phantom_is_drawn_as_a_second_phantom_and_can_be_hidden(
        ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, _ = ui
    scene = page.server.scene
    pred = scene.get_handle_by_name("/predicted")
    assert pred is not None and scene.get_handle_by_name("/predicted/ellipsoid") is not None
    page.publish(snap(0.0))  # a report, no forecast yet
    deadline = time.monotonic() + 5.0
    while page.stats().snapshots_seen < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert not pred.visible
    forecast = UiSnapshot(t_s=0.1, virtual_position=[1.0, 1.2, -0.5],
                          phantom_position=[0.8, 1.1, -0.4], predicted_position=[0.95, 1.2, -0.5],
                          predicted_attitude=[1.0, 0.0, 0.0, 0.0])
    assert forecast.predicted_error_norm == pytest.approx(0.05)
    page.publish(forecast)
    while page.stats().snapshots_seen < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert pred.visible
    np.testing.assert_allclose(pred.position, [0.95, 1.2, -0.5])
    page.panels.options.predicted.value = False  # the View toggle
    time.sleep(0.1)
    assert not pred.visible and scene.get_handle_by_name("/phantom").visible


def test_publish_is_cheap_for_the_caller(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, _ = ui
    s = snap(1.0)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        page.publish(s)
    per_call_us = (time.perf_counter() - t0) / n * 1e6
    assert per_call_us < 20.0, per_call_us  # typically well under 1 µs


def test_click_on_the_floor_sends_goto(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, cmds = ui
    # a ray from above, pointing down and forward, hits y = 0 at (1, 0, 2)
    origin, d = np.array([1.0, 4.0, 0.0]), np.array([0.0, -2.0, 1.0])
    np.testing.assert_allclose(floor_hit(origin, d, 0.0), [1.0, 0.0, 2.0])
    assert floor_hit(origin, -d, 0.0) is None  # pointing up
    controls = page.panels.controls
    controls.on_scene_click(SimpleNamespace(ray_origin=tuple(origin), ray_direction=tuple(d),
                                            client_id=7))
    got = list(cmds.drain())
    assert len(got) == 1 and got[0].name == "goto" and got[0].client_id == 7
    assert got[0].target_xz == pytest.approx((1.0, 2.0))
    assert got[0].altitude_m == pytest.approx(1.0)
    # outside the room: ignored
    controls.on_scene_click(SimpleNamespace(ray_origin=(9.0, 4.0, 0.0),
                                            ray_direction=(0, -1, 0), client_id=7))
    assert list(cmds.drain()) == []


@pytest.mark.slow  # the page in a real child process (multiprocessing spawn)
def test_separate_process_mode_serves_and_draws() -> None:
    """The default mode: the page in a child process fed through a pipe."""
    got: list[object] = []
    front = OperatorUI(UiConfig(port=0, render_hz=30.0), WS, got.append)
    try:
        url = front.start()
        with urllib.request.urlopen(url, timeout=5) as r:
            assert r.status == 200
        one = snap(1.0)
        n = 20000
        t0 = time.perf_counter()
        for _ in range(n):
            front.publish(one)
        assert (time.perf_counter() - t0) / n * 1e6 < 20.0
        deadline = time.monotonic() + 10.0
        while front.stats().snapshots_seen < 3 and time.monotonic() < deadline:
            front.publish(snap(time.monotonic()))
            time.sleep(0.05)
        s = front.stats()
        assert s.snapshots_seen >= 3 and s.frames > 0, s
        # the occupancy map's updates cross the pipe too (master/ui/map_view.py)
        from tests.ui.test_map_drawing import owner_with

        update = owner_with((0.0, 0.0)).draw(0.0)
        assert update is not None
        front.publish_map(update)
        tiles = sum(1 for p, _ in update.tiles.values() if len(p))
        while front.stats().map_tiles < tiles and time.monotonic() < deadline + 10.0:
            front.publish(snap(time.monotonic()))
            time.sleep(0.05)
        s = front.stats()
        assert s.map_updates == 1 and s.map_tiles == tiles > 0, s
        with pytest.raises(RuntimeError):
            _ = front.page  # not in this process
    finally:
        front.stop()
    assert front.url == ""


def test_buttons_dropdown_and_record_emit_commands(ui: tuple[OperatorPage, CommandQueue]) -> None:
    page, cmds = ui
    client = SimpleNamespace(client=SimpleNamespace(client_id=3))
    page.panels.controls.buttons["takeoff"]  # the button exists
    page.panels.controls.button_callback("takeoff")(client)
    page.panels.controls.hotkey_callback("hold")(client)
    page.panels.controls.pilot.value = "Scripted square"  # a snapshot's mirror: no command
    assert [c.name for c in cmds.drain()] == ["takeoff", "hold"]
    page.panels.controls.on_pilot(client)
    page.panels.controls.record.value = True
    page.panels.controls.on_record(client)
    got = list(cmds.drain())
    assert [(c.name, c.pilot, c.on) for c in got] == [("pilot", "square", None),
                                                      ("record", None, True)]
    assert all(c.client_id == 3 for c in got)


def test_fixed_top_camera_sees_the_whole_room() -> None:
    from master.ui.page import fixed_top_camera

    fov_y, aspect = np.radians(60.0), 1.6
    pos, look = fixed_top_camera(WS, fov_y, aspect)
    np.testing.assert_allclose(look, [0.0, 0.0, 0.0])
    h = pos[1] - look[1]
    assert h * np.tan(fov_y / 2) >= 4.0  # half the z extent fits vertically
    fov_x = 2 * np.arctan(np.tan(fov_y / 2) * aspect)
    assert h * np.tan(fov_x / 2) >= 4.0  # and the x extent horizontally
    assert 0 < pos[2] - look[2] < 0.05 * h  # tiny +z offset: screen up is −z (x right, z down)
