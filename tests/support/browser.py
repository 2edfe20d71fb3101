"""The real master and headless Chromium for the browser tests.

:class:`Master` is a ``python -m master`` process (own process group) whose output lines
are pumped in a thread; :func:`stop_master` stops it with SIGINT (it stops its slave),
then SIGKILLs what is left. :func:`chromium_context` is Debian's Chromium
(``make chromium``, never ``playwright install``) kept at a normal user's priority. The
rest reads the operator page: its status fields, element boxes and screenshots.
Used by ``tests/ui/test_browser.py`` and ``tests/ui/test_browser_operator.py``.
"""

from __future__ import annotations

import contextlib
import io
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.process import stop_process
from lab.browser import CHROMIUM, CHROMIUM_ARGS, renice_browser

REPO = Path(__file__).resolve().parents[2]
URL_RE = re.compile(r"^UI: (http://127\.0\.0\.1:\d+)")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie is not alive
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] != "Z"
    except (OSError, IndexError):
        return False


@dataclass
class Master:
    """The master process (own process group), its output lines and its slave's pid."""

    proc: subprocess.Popen[str]
    url: str = ""
    slave_pid: int | None = None
    lines: list[str] = field(default_factory=list)
    _q: queue.Queue[str] = field(default_factory=queue.Queue)

    def pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._q.put(line)

    def read(self) -> None:
        while True:
            try:
                self.lines.append(self._q.get_nowait())
            except queue.Empty:
                return

    def wait_line(self, pattern: re.Pattern[str], timeout_s: float,
                  start: int = 0) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        i = start
        while True:
            self.read()
            for k in range(i, len(self.lines)):
                if m := pattern.search(self.lines[k]):
                    return m
            i = len(self.lines)
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.read()
                raise AssertionError(f"no {pattern.pattern!r} from the master:\n"
                                     + "".join(self.lines[-40:]))
            time.sleep(0.05)

    def kill(self) -> None:
        """Last resort: SIGKILL the master's group and the slave (own session)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        if self.slave_pid is not None and alive(self.slave_pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.slave_pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)


def stop_master(m: Master) -> None:
    """SIGINT (the master stops its slave), then SIGKILL whatever is left."""
    stop_process(m.proc, grace_s=15, signals=(signal.SIGINT,), group=True, name="master")
    m.kill()


def ensure_chromium() -> None:
    if not os.access(CHROMIUM, os.X_OK) and shutil.which("make"):
        subprocess.run(["make", "chromium"], cwd=REPO, check=False, timeout=600)
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip("no /usr/bin/chromium (make chromium failed)")


@contextlib.contextmanager
def chromium_context(profile: Path) -> Iterator[Any]:
    """Headless Chromium with a persistent ``profile``, kept at a normal user's priority
    (skipped without /usr/bin/chromium). The launch is :func:`lab.browser.chromium_context`'s,
    written out here so that tests/test_every_test_asserts.py, which follows imports
    from ``tests`` only, sees that it starts a browser."""
    ensure_chromium()
    from playwright.sync_api import sync_playwright

    stop_renice = threading.Event()

    def renice_loop() -> None:
        while not stop_renice.wait(0.2):
            renice_browser(str(profile))

    with sync_playwright() as pw:
        threading.Thread(target=renice_loop, daemon=True).start()
        context = pw.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, args=CHROMIUM_ARGS,
            viewport={"width": 1400, "height": 900})
        renice_browser(str(profile))
        try:
            yield context
        finally:
            stop_renice.set()
            context.close()


# Software WebGL keeps the page's main thread busy, so Playwright's actionability
# checks (waiting for stable frames) are slow; the helpers below read the DOM in one
# evaluate() each and click with force=True (real mouse events at the element).
JS_FIELDS = """() => Object.fromEntries([...document.querySelectorAll('td[data-field]')]
    .map(td => [td.dataset.field, td.innerText.trim()]))"""
JS_BOX = """(text) => { const el = [...document.querySelectorAll('button, div, span, label')]
    .find(e => e.innerText && e.innerText.trim() === text && e.children.length <= 3);
    if (!el) return null; const r = el.getBoundingClientRect();
    return {x: r.x, y: r.y, width: r.width, height: r.height}; }"""
JS_INPUT = """(label) => { const l = [...document.querySelectorAll('label, p, div')]
    .find(l => l.innerText && l.innerText.trim() === label && l.children.length <= 1);
    if (!l) return null;
    const byId = l.htmlFor && document.getElementById(l.htmlFor);
    if (byId) return byId.value;
    for (let p = l.parentElement, k = 0; p && k < 4; p = p.parentElement, k++) {
        const i = p.querySelector('input, select, textarea'); if (i) return i.value; }
    return null; }"""


def status_fields(page: object) -> dict[str, str]:
    return page.evaluate(JS_FIELDS)  # type: ignore[attr-defined]


def wait_for_status(page: object, what: str, ok: Callable[[dict[str, str]], bool],
          timeout_s: float = 20.0) -> dict[str, str]:
    deadline = time.monotonic() + timeout_s
    f: dict[str, str] = {}
    while time.monotonic() < deadline:
        f = status_fields(page)
        if ok(f):
            return f
        time.sleep(0.1)
    raise AssertionError(f"page status never showed {what}: {f}")


def virtual_position(fields: dict[str, str]) -> np.ndarray:
    """The virtual drone's position from the status row ``+x +y +z m``."""
    return np.array([float(v) for v in fields["Position ξ_v"].split()[:3]])


def blur(page: object) -> None:
    """Take the focus off a widget: viser ignores hotkeys typed into a control."""
    page.evaluate("() => document.activeElement && document.activeElement.blur()")  # type: ignore[attr-defined]


def element_box(page: object, text: str) -> dict[str, float]:
    box = page.evaluate(JS_BOX, text)  # type: ignore[attr-defined]
    assert box is not None, f"no element with text {text!r}"
    return box


def screenshot(page: object, path: Path | None = None) -> np.ndarray:
    from PIL import Image

    # close viser's "software WebGL" notice so it does not cover the canvas
    closed = page.evaluate("() => { const b = [...document.querySelectorAll("  # type: ignore[attr-defined]
                           "'.mantine-Notification-closeButton')]; "
                           "b.forEach(x => x.click()); return b.length; }")
    if closed:
        time.sleep(0.5)  # its closing animation
    png = page.screenshot(path=str(path) if path else None)  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def canvas(page: object, img: np.ndarray) -> np.ndarray:
    """The part of the 3D canvas between the views panel and the control panel."""
    left = element_box(page, "(B) Top view following the drone")
    right = element_box(page, "Take off (T)")
    x0 = int(left["x"] + left["width"] + 60)
    x1 = int(right["x"] - 30)
    assert x1 - x0 > 200, (x0, x1)
    return img[160:, x0:x1]


def top_view_images(page: object) -> list[np.ndarray]:
    from PIL import Image

    imgs = page.locator("img")  # type: ignore[attr-defined]
    out = []
    for k in range(imgs.count()):
        el = imgs.nth(k)
        if (el.evaluate("i => i.naturalWidth") or 0) >= 200:
            out.append(np.asarray(Image.open(io.BytesIO(el.screenshot())).convert("RGB")))
    return out
