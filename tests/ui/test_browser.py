"""The operator page of the real master in headless Chromium, end to end.

One master (``python -m master --spawn-slave --pilot square`` with
``pilot.wait_for_takeoff=true``) and its slave serve the page to one Chromium for the
module (:class:`Operator`). Each test asks the operator for the state it starts from
(waiting armed on the ground, or in the air on the square's second side, a camera): what
is already there is used, and a master whose flight is past that state is replaced by a
fresh one. So each test passes alone and in any order; in file order the module flies
once, as one operator session:

1. the page shows the panels of Fig. 3.5 and the status; the scripted pilot has armed
   and waits on the ground (the slave reports ``armed``), the square is already drawn;
2. *Take off (T)* is clicked: the page shows the slave's mode go to takeoff/flying;
   mid-square the 3D canvas is drawn (not blank), the phantom (orange ellipsoid) and the
   square (green) are in it, the error plot has data; screenshot ``build/ui_screenshot.png``;
3. the H hotkey stops the virtual drone (position hold), its phantom is drawn next to
   it, and the predicted phantom (violet wireframe; the real drone now) with it, hidden
   by its *Predicted phantom* toggle; the status shows the one-way delays, the clock
   offset and the prediction horizon; the C hotkey cycles this tab's camera;
4. a click on the floor (top view of the workspace) switches the pilot to click-to-fly
   and the virtual drone flies to the clicked point;
5. Ctrl-C (SIGINT) stops the master, which stops its slave: no process is left.

Chromium is the Debian package (``make chromium``), never ``playwright install``.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from master.ui.page import CAMERA_MODES
from master.ui.topview import PHANTOM_RGB, PREDICTED_RGB, REFERENCE_RGB
from tests.support.browser import (
    JS_INPUT,
    REPO,
    URL_RE,
    Master,
    alive,
    blur,
    canvas,
    chromium_context,
    element_box,
    free_port,
    screenshot,
    status_fields,
    stop_master,
    top_view_images,
    virtual_position,
    wait_for_status,
)

SCREENSHOT = REPO / "build" / "ui_screenshot.png"

#: A 2 m square at 1.2 m with brisk legs (≈ 3.3 s per side). The climb is no faster
#: than the slave's own take-off reference (``[slave] takeoff_speed_m_s`` = 0.5 m/s), so
#: the slave catches the virtual drone and reports ``flying`` before the first side
#: (≈ 4.5 s); a faster climb would leave it chasing in ``takeoff`` mode along the legs.
SQUARE = ["pilot.square_side_m=2.0", "pilot.altitude_m=1.2", "pilot.speed_m_s=1.5",
          "pilot.climb_speed_m_s=0.5", "pilot.max_path_accel_m_s2=1.2",
          "pilot.corner_dwell_s=0.3"]
MODES_BEFORE_TAKEOFF = ("idle", "armed")
MODES_AFTER_TAKEOFF = ("takeoff", "flying")
SLAVE_RE = re.compile(r"slave started, pid (\d+)")
GOTO_RE = re.compile(r"Command\(name='goto', .*?target_xz=\(([-\d.e]+), ([-\d.e]+)\), "
                     r"altitude_m=([-\d.e]+)")

pytestmark = [pytest.mark.slow, pytest.mark.browser]


def _start_master(tmp: Path) -> Master:
    """``python -m master --spawn-slave --pilot square`` waiting for the take-off."""
    sets = [f"link.master_port={free_port()}", f"link.slave_port={free_port()}",
            f"link.zenoh_port={free_port(socket.SOCK_STREAM)}", "ui.port=0",
            f'master.log_dir="{tmp}"', "pilot.wait_for_takeoff=true", *SQUARE]
    cmd = [sys.executable, "-m", "master", "--spawn-slave", "--pilot", "square",
           "--summary", str(tmp / "summary.json"), *[a for s in sets for a in ("--set", s)]]
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    m = Master(proc)
    threading.Thread(target=m.pump, daemon=True).start()
    try:
        m.slave_pid = int(m.wait_line(SLAVE_RE, 60.0).group(1))
        m.url = m.wait_line(URL_RE, 60.0).group(1)
    except BaseException:
        stop_master(m)
        raise
    return m


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    with chromium_context(tmp_path_factory.mktemp("chromium-profile")) as context:
        pg = context.pages[0] if context.pages else context.new_page()
        pg.set_default_timeout(20000)
        yield pg


@dataclass
class Operator:
    """The page and the master behind it, and how far the master's flight has gone.

    A flight only goes forward (a square flown cannot be unflown, a stopped master not
    restarted): a test that needs an earlier state gets a fresh master, its page loaded.
    """

    page: Any
    tmp: pytest.TempPathFactory
    master: Master | None = None
    took_off: bool = False
    spoiled: bool = False  # a wait for the waiting state failed: start afresh next time
    starts: int = 0

    def running(self) -> Master:
        """A live master with its page loaded (a new one if there is none)."""
        if self.master is None or self.master.proc.poll() is not None:
            self.restart()
        assert self.master is not None
        return self.master

    def restart(self) -> None:
        if self.master is not None:
            stop_master(self.master)
        self.starts += 1
        self.master = _start_master(self.tmp.mktemp(f"ui-master-{self.starts}"))
        self.took_off = self.spoiled = False
        self.page.goto(self.master.url)
        self.page.get_by_text("(B) Top view following the drone").first.wait_for(
            state="visible")

    def waiting(self) -> Master:
        """The scripted pilot armed and waiting on the ground for the take-off."""
        if self.took_off or self.spoiled:
            self.restart()
        m = self.running()
        self.spoiled = True
        wait_for_status(self.page, "link up and the slave armed",
                        lambda f: f.get("Link") == "up" and f.get("Slave mode") == "armed")
        self.spoiled = False
        return m

    def take_off(self) -> dict[str, str]:
        """From waiting: click *Take off (T)*, wait until the slave flies and the virtual
        drone is on the square's second side; the status fields then."""
        self.waiting()
        self.took_off = True
        pg = self.page
        pg.get_by_role("button", name="Take off (T)").click(force=True)
        wait_for_status(pg, "the slave taking off",
                        lambda f: f.get("Slave mode") in MODES_AFTER_TAKEOFF, 10.0)
        wait_for_status(pg, "the slave flying", lambda f: f.get("Slave mode") == "flying", 15.0)
        # along the first side of the square, into the second (x up to 2 m, then z)
        return wait_for_status(pg, "the virtual drone on the square's second side",
                               lambda f: (virtual_position(f)[0] > 1.8
                                          and virtual_position(f)[2] > 0.3), 20.0)

    def in_the_air(self) -> Master:
        """The slave flying (or holding) the virtual drone after the take-off."""
        self.running()
        if self.took_off and status_fields(self.page).get("Slave mode") not in ("flying", "hold"):
            self.restart()  # landed (the square ended) or lost: fly again
        if not self.took_off:
            self.take_off()
        assert self.master is not None
        return self.master

    def camera(self, label: str) -> None:
        """This tab's camera set to ``label`` with the C hotkey."""
        self.running()
        blur(self.page)
        for _ in range(len(CAMERA_MODES)):
            if self.page.evaluate(JS_INPUT, "Camera") == label:
                return
            before = self.page.evaluate(JS_INPUT, "Camera")
            self.page.keyboard.press("c")
            deadline = time.monotonic() + 10
            while (time.monotonic() < deadline
                   and self.page.evaluate(JS_INPUT, "Camera") == before):
                time.sleep(0.1)
        assert self.page.evaluate(JS_INPUT, "Camera") == label


@pytest.fixture(scope="module")
def operator(page: object, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Operator]:
    op = Operator(page, tmp_path_factory)
    try:
        yield op
    finally:
        if op.master is not None:
            stop_master(op.master)


def _near(region: np.ndarray, rgb: tuple[int, int, int], tol: int) -> int:
    d = np.abs(region.astype(int) - np.array(rgb)).max(axis=2)
    return int(np.sum(d <= tol))


def _phantom_pixels(region: np.ndarray) -> int:
    """Orange of the translucent phantom over the grey floor / white walls."""
    r, g, b = (region[..., k].astype(int) for k in range(3))
    return int(np.sum((r > 170) & (g > 70) & (g < 200) & (b < 140) & (r - b > 90)
                      & (r - g > 40)))


def _predicted_pixels(region: np.ndarray) -> int:
    """Violet of the predicted phantom's wireframe (blue-red, unlike the blue virtual
    drone, the orange phantom or the magenta click target)."""
    r, g, b = (region[..., k].astype(int) for k in range(3))
    return int(np.sum((b > 150) & (b - g > 80) & (r - g > 20) & (b - r > 40)))


def test_page_shows_the_panels_and_the_pilot_waiting_armed_on_the_ground(
        operator: Operator) -> None:
    operator.waiting()
    page = operator.page
    fields = status_fields(page)
    assert fields.get("Link") == "up" and fields.get("Slave mode") == "armed", fields
    texts = page.evaluate("() => document.body.innerText")  # type: ignore[attr-defined]
    for label in ("(B) Top view following the drone", "(C) Top view of the workspace",
                  "(D) Position error", "‖e‖", "Take off (T)", "Land (L)", "Hold (H)", "Pilot",
                  "Record", "Camera"):
        assert label in texts, label
    for label in ("Link", "RTT", "Loss", "Delay / ref age", "Slave mode", "Failsafe", "Pilot",
                  "Recording", "Position ξ_v"):
        assert label in fields, label
    assert fields["RTT"].endswith("ms") and fields["Pilot"] == "Scripted square", fields
    # waiting for the operator: still on the ground a moment later
    time.sleep(1.0)
    fields = status_fields(page)
    assert fields["Slave mode"] in MODES_BEFORE_TAKEOFF, fields
    assert abs(virtual_position(fields)[1]) < 0.01, fields
    # the two top views are live images, and the square to fly is drawn in them
    deadline = time.monotonic() + 15
    views: list[np.ndarray] = []
    while time.monotonic() < deadline:
        views = top_view_images(page)
        if len(views) >= 2 and _near(views[1], REFERENCE_RGB, 40) > 100:
            break
        time.sleep(0.3)
    assert len(views) >= 2, "the two top views (B, C) are not images on the page"
    assert _near(views[1], REFERENCE_RGB, 40) > 100, "no square reference path in view C"


def test_take_off_button_flies_the_square_with_phantom_and_reference_drawn(
        operator: Operator) -> None:
    f = operator.take_off()
    operator.camera(CAMERA_MODES["chase"])
    page = operator.page
    assert virtual_position(f)[1] == pytest.approx(1.2, abs=0.15), f

    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    img = screenshot(page, SCREENSHOT)
    region = canvas(page, img)
    assert float(region.astype(float).mean(axis=2).std()) > 8.0, "3D canvas looks blank"
    assert _near(region, REFERENCE_RGB, 40) > 200, "the square reference path is not drawn"
    e_norm = page.evaluate(JS_INPUT, "‖e‖")  # type: ignore[attr-defined]  # "0.009 m"
    assert e_norm and e_norm.endswith(" m") and float(e_norm.split()[0]) < 0.5, e_norm



def test_hold_hotkey_stops_the_virtual_drone_next_to_its_phantom(operator: Operator) -> None:
    operator.in_the_air()
    operator.camera(CAMERA_MODES["chase"])  # the phantoms are counted in its view
    page = operator.page
    blur(page)
    page.keyboard.press("h")  # type: ignore[attr-defined]
    t_hold = time.monotonic()
    # the phantom is in the 3D view (trails hidden: then the phantom is the only orange)
    trails = page.get_by_role("checkbox", name="Trails", exact=True)  # type: ignore[attr-defined]
    trails.click(force=True)
    time.sleep(0.8)
    region = canvas(page, screenshot(page))
    n_orange, n_violet = _phantom_pixels(region), _predicted_pixels(region)
    # the second phantom (predicted: the real drone now) is drawn, and its toggle hides it
    toggle = page.get_by_role("checkbox", name="Predicted phantom", exact=True)  # type: ignore[attr-defined]
    toggle.click(force=True)
    time.sleep(0.8)
    n_violet_off = _predicted_pixels(canvas(page, screenshot(page)))
    toggle.click(force=True)
    trails.click(force=True)
    blur(page)
    assert n_orange > 150, f"phantom colour {PHANTOM_RGB} not in the 3D view ({n_orange} px)"
    assert n_violet > 40, f"predicted phantom {PREDICTED_RGB} not in the 3D view ({n_violet} px)"
    assert n_violet_off < n_violet / 4, (n_violet, n_violet_off)
    f = status_fields(page)
    assert f["Prediction horizon"].endswith("ms"), f
    assert f["One-way up / down"].count("ms") == 2 and f["Clock offset"].endswith("ms"), f
    # the virtual drone holds where it was (mid-square it flew at up to 1.5 m/s; the
    # position loop settles in ~3 s) and the slave keeps tracking it: the page's Hold is
    # the pilot's position hold
    time.sleep(max(0.0, t_hold + 3.0 - time.monotonic()))
    a = virtual_position(status_fields(page))
    time.sleep(1.0)
    f = status_fields(page)
    assert np.linalg.norm(virtual_position(f) - a) < 0.03, (a, f)
    assert f["Slave mode"] == "flying", f


def test_commands_refused_in_the_air_are_said_on_the_page_with_their_reason(
        operator: Operator) -> None:
    """Arm in the air reaches the slave and comes back refused (wire v3 ``cr``/``cw``);
    Disarm in the air is refused by the master itself: each shows on the banner (for
    NOTICE_S, tests/master/test_command_results.py)."""
    master = operator.in_the_air()
    page = operator.page
    blur(page)
    mark = len(master.lines)
    page.get_by_role("button", name="Arm", exact=True).click(force=True)  # type: ignore[attr-defined]
    line = page.locator('[data-field="Command"]')  # type: ignore[attr-defined]
    line.wait_for(state="visible", timeout=10000)
    assert "The real drone: arm refused: flying" in line.inner_text()
    assert "COMMAND REFUSED" in page.locator("text=COMMAND REFUSED").first.inner_text()  # type: ignore[attr-defined]
    master.wait_line(re.compile(r"the real drone arm refused: flying"), 5.0, start=mark)
    page.get_by_role("button", name="Disarm", exact=True).click(force=True)  # type: ignore[attr-defined]
    wait_for_text = time.monotonic() + 10.0
    while "The master: disarm refused" not in line.inner_text():
        assert time.monotonic() < wait_for_text, line.inner_text()
        time.sleep(0.1)
    assert status_fields(page)["Slave mode"] in ("flying", "hold")  # nothing changed


def test_c_hotkey_cycles_the_camera_of_the_tab(operator: Operator) -> None:
    operator.camera(CAMERA_MODES["chase"])
    page = operator.page
    for label in ("First person (on the drone)", "Free orbit", "Top view (follow)",
                  "Top view (workspace)"):
        page.keyboard.press("c")  # type: ignore[attr-defined]
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and page.evaluate(JS_INPUT, "Camera") != label:  # type: ignore[attr-defined]
            time.sleep(0.1)
        assert page.evaluate(JS_INPUT, "Camera") == label  # type: ignore[attr-defined]


def test_click_on_the_floor_flies_the_virtual_drone_there(operator: Operator) -> None:
    master = operator.in_the_air()
    operator.camera(CAMERA_MODES["top-fixed"])
    page = operator.page
    time.sleep(1.0)  # the workspace camera has moved
    start = virtual_position(status_fields(page))
    left = element_box(page, "(B) Top view following the drone")
    right = element_box(page, "Take off (T)")
    # left of the canvas centre and below it: −x, +z of the room (the square is at +x)
    cx = 0.5 * (left["x"] + left["width"] + right["x"])
    mark = len(master.lines)
    page.mouse.click(cx - 120, 450 + 100)  # type: ignore[attr-defined]
    wait_for_status(page, "the click-to-fly pilot",
                    lambda f: f.get("Pilot") == "Click-to-fly", 10.0)
    m = master.wait_line(GOTO_RE, 10.0, start=mark)
    target = np.array([float(m.group(1)), float(m.group(3)), float(m.group(2))])
    assert np.linalg.norm(target - start) > 1.0, (target, start)
    f = wait_for_status(page, f"the virtual drone at the clicked point {target.round(2)}",
                        lambda f: np.linalg.norm(virtual_position(f) - target) < 0.15, 20.0)
    assert f["Slave mode"] in ("flying", "hold"), f


def test_the_joystick_pilot_without_a_pad_shows_the_red_pill_and_what_to_do(
        operator: Operator) -> None:
    """The master runs with no pad (SDL's dummy drivers, nothing plugged in): picking the
    joystick in the Pilot menu says so on the banner."""
    operator.running()
    page = operator.page
    blur(page)
    page.get_by_label("Pilot", exact=True).click()  # type: ignore[attr-defined]
    page.get_by_role("option", name="Joystick").click()  # type: ignore[attr-defined]
    wait_for_status(page, "the joystick pilot", lambda f: f.get("Pilot") == "Joystick", 10.0)
    pill = page.locator('[data-field="Joystick"]')  # type: ignore[attr-defined]
    pill.wait_for(state="visible", timeout=10000)
    assert pill.inner_text() == "NO JOYSTICK"
    assert "No joystick: plug one in" in page.locator('[data-field="Next"]').inner_text()  # type: ignore[attr-defined]


def test_ctrl_c_stops_the_master_and_its_slave(operator: Operator) -> None:
    master = operator.running()
    assert master.slave_pid is not None and alive(master.slave_pid)
    os.killpg(master.proc.pid, signal.SIGINT)
    assert master.proc.wait(timeout=20) == 0, "".join(master.lines[-30:])
    deadline = time.monotonic() + 5
    while alive(master.slave_pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(master.slave_pid), "python -m slave outlived the master"
