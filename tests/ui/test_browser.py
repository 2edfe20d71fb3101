"""The operator page in headless Chromium: panels, status, a button, a hotkey, a click.

The page comes from one fixture, ``page_url``, which runs :data:`PAGE_COMMAND` and
reads the first ``http://127.0.0.1:PORT`` it prints. Today that is the demo feeder;
the master process (``python -m master --spawn-slave --pilot square``) prints the same
kind of line, so switching is a one-line change of :data:`PAGE_COMMAND` (and of
:data:`MODE_AFTER_TAKEOFF` if the slave names its modes differently).

Chromium is the Debian package (``make chromium``), never ``playwright install``.
"""

from __future__ import annotations

import io
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
SCREENSHOT = REPO / "build" / "ui_screenshot.png"

PAGE_COMMAND = [sys.executable, "-m", "master.ui.demo", "--port", "0"]
"""How the page under test is started (swap for the real master later)."""
MODE_AFTER_TAKEOFF = "flying"
MODE_AFTER_HOLD = "hold"
URL_RE = re.compile(r"http://127\.0\.0\.1:\d+")
PHANTOM_RGB = (255, 128, 0)

pytestmark = pytest.mark.browser


def _ensure_chromium() -> None:
    if not os.access(CHROMIUM, os.X_OK) and shutil.which("make"):
        subprocess.run(["make", "chromium"], cwd=REPO, check=False, timeout=600)
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip("no /usr/bin/chromium (make chromium failed)")


@pytest.fixture(scope="module")
def page_url() -> Iterator[str]:
    """Start the page process and yield the URL it prints."""
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(PAGE_COMMAND, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    url = None
    seen: list[str] = []
    deadline = time.monotonic() + 40.0
    while url is None and time.monotonic() < deadline and proc.poll() is None:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            continue
        seen.append(line)
        m = URL_RE.search(line)
        if m:
            url = m.group(0)
    if url is None:
        proc.kill()
        pytest.fail("page process printed no URL:\n" + "".join(seen[-30:]))
    try:
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.fixture(scope="module")
def browser_page(page_url: str) -> Iterator[object]:
    _ensure_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 1400, "height": 900})
        page = context.new_page()
        page.set_default_timeout(15000)
        page.goto(page_url)
        try:
            yield page
        finally:
            context.close()
            browser.close()


# Software WebGL keeps the page's main thread busy, so Playwright's actionability
# checks (waiting for stable frames) are slow; the helpers below read the DOM in one
# evaluate() each and click with force=True (real mouse events at the element).
_JS_FIELDS = """() => Object.fromEntries([...document.querySelectorAll('td[data-field]')]
    .map(td => [td.dataset.field, td.innerText.trim()]))"""
_JS_BOX = """(text) => { const el = [...document.querySelectorAll('button, div, span, label')]
    .find(e => e.innerText && e.innerText.trim() === text && e.children.length <= 3);
    if (!el) return null; const r = el.getBoundingClientRect();
    return {x: r.x, y: r.y, width: r.width, height: r.height}; }"""


def _fields(page: object) -> dict[str, str]:
    return page.evaluate(_JS_FIELDS)  # type: ignore[attr-defined]


def _field(page: object, label: str) -> str:
    return _fields(page).get(label, "")


def _wait_field(page: object, label: str, value: str, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    got = ""
    while time.monotonic() < deadline:
        got = _field(page, label)
        if got == value:
            return
        time.sleep(0.1)
    raise AssertionError(f"status {label!r} is {got!r}, expected {value!r}")


def _box(page: object, text: str) -> dict[str, float]:
    box = page.evaluate(_JS_BOX, text)  # type: ignore[attr-defined]
    assert box is not None, f"no element with text {text!r}"
    return box


def _screenshot(page: object, path: Path | None = None) -> np.ndarray:
    from PIL import Image

    png = page.screenshot(path=str(path) if path else None)  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def _canvas_region(img: np.ndarray, left: dict[str, float], right: dict[str, float]
                   ) -> np.ndarray:
    """The part of the 3D canvas between the views panel and the control panel."""
    x0 = int(left["x"] + left["width"] + 60)
    x1 = int(right["x"] - 30)
    assert x1 - x0 > 200, (x0, x1)
    return img[160:, x0:x1]


def _phantom_pixels(region: np.ndarray) -> int:
    r, g, b = (region[..., k].astype(int) for k in range(3))
    return int(np.sum((r > 170) & (g > 70) & (g < 200) & (b < 140) & (r - b > 90) & (r - g > 40)))


def test_operator_page(browser_page: object) -> None:
    page = browser_page
    # -- the panels of Fig. 3.5 and the status fields, found by their labels -----------
    page.get_by_text("(B) Top view following the drone").first.wait_for(state="visible")  # type: ignore[attr-defined]
    _wait_field(page, "Link", "up")
    texts = page.evaluate("() => document.body.innerText")  # type: ignore[attr-defined]
    for label in ("(B) Top view following the drone", "(C) Top view of the workspace",
                  "(D) Position error", "‖e‖", "Take off (T)", "Land (L)", "Hold (H)", "Pilot",
                  "Record", "Camera"):
        assert label in texts, label
    fields = _fields(page)
    for label in ("Link", "RTT", "Loss", "Delay / ref age", "Slave mode", "Failsafe", "Pilot",
                  "Recording"):
        assert label in fields, label
    assert fields["RTT"].endswith("ms"), fields
    # the two top views are live images
    deadline = time.monotonic() + 15
    widths: list[int] = []
    while time.monotonic() < deadline:
        widths = page.evaluate("() => [...document.images].map(i => i.naturalWidth)")  # type: ignore[attr-defined]
        if sum(w >= 200 for w in widths) >= 2:
            break
        time.sleep(0.2)
    assert sum(w >= 200 for w in widths) >= 2, widths
    # close viser's "software WebGL" notice so it does not cover the canvas
    page.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton')"  # type: ignore[attr-defined]
                  ".forEach(b => b.click())")

    # -- a button and a hotkey change the mode the slave reports ------------------------
    assert _field(page, "Slave mode") != MODE_AFTER_TAKEOFF
    page.get_by_role("button", name="Take off (T)").click(force=True)  # type: ignore[attr-defined]
    _wait_field(page, "Slave mode", MODE_AFTER_TAKEOFF)
    time.sleep(4.0)  # climb and fly a little: drone and phantom apart, trails drawn

    # -- the canvas is drawn --------------------------------------------------------------
    left = _box(page, "(B) Top view following the drone")
    right = _box(page, "Take off (T)")
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    region = _canvas_region(_screenshot(page, SCREENSHOT), left, right)
    assert float(region.astype(float).mean(axis=2).std()) > 8.0, "3D canvas looks blank"

    page.keyboard.press("h")  # type: ignore[attr-defined]  # the Hold hotkey
    _wait_field(page, "Slave mode", MODE_AFTER_HOLD)

    # -- the phantom is in the 3D view (trails hidden: the phantom is the only orange) --
    trails = page.get_by_role("checkbox", name="Trails", exact=True)  # type: ignore[attr-defined]
    trails.click(force=True)
    time.sleep(1.0)
    n_orange = _phantom_pixels(_canvas_region(_screenshot(page), left, right))
    assert n_orange > 150, f"phantom colour {PHANTOM_RGB} not found in the 3D view ({n_orange} px)"
    trails.click(force=True)

    # -- click-to-fly: a click on the floor in the 3D view sends goto -------------------
    page.mouse.click(right["x"] - 200, 860)  # type: ignore[attr-defined]
    _wait_field(page, "Pilot", "Click-to-fly")

    # -- the C hotkey cycles this tab's camera: chase → free orbit ----------------------
    js_camera = """() => { const l = [...document.querySelectorAll('label')]
        .find(l => l.innerText.trim() === 'Camera');
        return document.getElementById(l.htmlFor).value; }"""
    assert page.evaluate(js_camera).startswith("Chase")  # type: ignore[attr-defined]
    page.keyboard.press("c")  # type: ignore[attr-defined]
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and page.evaluate(js_camera) != "Free orbit":  # type: ignore[attr-defined]
        time.sleep(0.1)
    assert page.evaluate(js_camera) == "Free orbit"  # type: ignore[attr-defined]
