"""Debian's headless Chromium for the operator page, as the soak, the page benchmark and
the browser tests start it (Playwright with ``executable_path``, never a download).

Run as root, Chromium lifts its GPU/compositor threads to nice −8, above the master's and
the slave's loops (a normal user's browser cannot): on two cores its start-up then
starves both for ~0.5 s and the slave's link failsafe trips. :func:`chromium_context`
keeps every thread of the browser at nice 0 while it runs.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def renice_browser(marker: str, nice: int = 0) -> int:
    """Give every thread of the Chromium started with ``marker`` (its user-data-dir) in
    its command line the niceness ``nice`` when it has raised itself above it. Returns
    the number of threads changed."""
    changed = 0
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if marker not in (proc / "cmdline").read_bytes().decode(errors="replace"):
                continue
            for task in (proc / "task").iterdir():
                tid = int(task.name)
                if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                    os.setpriority(os.PRIO_PROCESS, tid, nice)
                    changed += 1
        except (OSError, ValueError):
            continue
    return changed


@contextlib.contextmanager
def chromium_context(profile: Path, renice_every_s: float) -> Iterator[Any]:
    """Headless Chromium with a persistent ``profile`` (a Playwright browser context),
    its threads put back at nice 0 every ``renice_every_s`` while it runs."""
    from playwright.sync_api import sync_playwright

    stop_renice = threading.Event()

    def renice_loop() -> None:
        while not stop_renice.wait(renice_every_s):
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
