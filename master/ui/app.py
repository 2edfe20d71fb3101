"""OperatorUI: what the master constructs, publishes to and receives commands from.

Usage from the master process::

    commands = CommandQueue()
    ui = OperatorUI(UiConfig.from_section(cf.section("ui", required=False)), workspace,
                    on_command=commands)
    url = ui.start()                 # blocks until the page is served; the real URL
    print(f"operator page: {url}")
    while running:                   # the 500 Hz – 1 kHz loop
        ...
        ui.publish(UiSnapshot(t_s=t, virtual_position=xi_v, ...))   # O(1), never blocks
        for cmd in commands.drain():
            ...
    ui.stop()

Where the page runs (``[ui] separate_process``):

* ``true`` (default): the Viser server and the render thread live in a child process
  (``multiprocessing`` *spawn*), so their Python work never competes with the
  simulation loop for the GIL. In the master process, :meth:`OperatorUI.publish`
  stores a reference; one light forwarding thread sends each new snapshot to the
  child (checked at 3 × ``render_hz``; a pickle of < 1 kB) and hands the commands
  coming back to ``on_command``. Command latency ≤ one render period.
* ``false``: the page runs in threads of the master process (:class:`OperatorPage`);
  ``publish`` is the same attribute store, but the render thread and viser's event
  loop share the GIL with the caller. Tests use this mode to inspect the scene tree.

``on_command`` is called on a background thread in both modes: keep it short and
thread-safe (:class:`CommandQueue` is).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from typing import Any

from common.control.workspace import Workspace
from master.ui.config import UiConfig
from master.ui.map_view import MapDraw
from master.ui.page import CAMERA_MODES, HOTKEYS, OperatorPage
from master.ui.render_stats import RenderStats
from master.ui.snapshot import Command, UiSnapshot

log = logging.getLogger(__name__)

__all__ = ["CAMERA_MODES", "HOTKEYS", "CommandQueue", "OperatorUI", "RenderStats"]

_START_TIMEOUT_S = 60.0
_EMPTY_STATS = RenderStats(0, 0.0, 0.0, 0.0, 0, 0.0, 0, 0)


class CommandQueue:
    """A thread-safe ``on_command`` sink: pass it to :class:`OperatorUI`, then
    :meth:`drain` it from the master loop."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[Command] = queue.SimpleQueue()

    def __call__(self, cmd: Command) -> None:
        self._q.put(cmd)

    def drain(self) -> Iterator[Command]:
        while True:
            try:
                yield self._q.get_nowait()
            except queue.Empty:
                return


class OperatorUI:
    """The operator page as the master sees it: construct, :meth:`start`,
    :meth:`publish`, receive commands through ``on_command``, :meth:`stop`."""

    def __init__(self, config: UiConfig, workspace: Workspace,
                 on_command: Callable[[Command], None]) -> None:
        self.config = config
        self.workspace = workspace
        self._on_command = on_command
        self._latest: UiSnapshot | None = None
        self._map: MapDraw | None = None  # map updates not sent yet, merged
        self._map_lock = threading.Lock()
        self._page: OperatorPage | None = None
        self._proc: Any = None
        self._conn: Connection | None = None
        self._forwarder: threading.Thread | None = None
        self._stop = threading.Event()
        self._stats = _EMPTY_STATS
        self._url = ""

    # -- public API ------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The URL served (empty before :meth:`start`)."""
        return self._url

    @property
    def page(self) -> OperatorPage:
        """The in-process page (only with ``separate_process = false``)."""
        if self._page is None:
            raise RuntimeError("the page is not running in this process "
                               "(start() not called, or [ui] separate_process = true)")
        return self._page

    def start(self) -> str:
        """Serve the page; return the URL actually served (viser moves to the next
        free port when the requested one is taken)."""
        if self._url:
            return self._url
        if not self.config.separate_process:
            self._page = OperatorPage(self.config, self.workspace, self._on_command)
            self._url = self._page.start()
            return self._url
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_page_process, name="operator-ui", daemon=True,
                                 args=(self.config, self.workspace, child,
                                       logging.getLogger().getEffectiveLevel()))
        self._proc.start()
        child.close()
        self._conn = parent
        deadline = time.monotonic() + _START_TIMEOUT_S
        while True:
            if parent.poll(0.1):
                kind, payload = parent.recv()
                if kind == "url":
                    self._url = str(payload)
                    break
                if kind == "error":
                    self._reap()
                    raise RuntimeError(f"operator page failed to start: {payload}")
            if not self._proc.is_alive() or time.monotonic() > deadline:
                self._reap()
                raise RuntimeError("operator page process did not start")
        self._stop.clear()
        self._forwarder = threading.Thread(target=self._forward, name="operator-ui-link",
                                           daemon=True)
        self._forwarder.start()
        log.info("operator page at %s (pid %d)", self._url, self._proc.pid)
        return self._url

    def publish(self, snapshot: UiSnapshot) -> None:
        """Offer the newest snapshot. O(1), lock-free, never blocks: only the newest
        one is drawn; older ones are dropped."""
        if self._page is not None:
            self._page.publish(snapshot)
        else:
            self._latest = snapshot

    def publish_map(self, update: MapDraw) -> None:
        """Offer an update of the occupancy map (:mod:`master.ui.map_view`); never blocks.
        Updates carry only what changed: none is dropped, those not sent yet merge."""
        if self._page is not None:
            self._page.publish_map(update)
            return
        with self._map_lock:
            self._map = update if self._map is None else self._map.merged(update)

    def stats(self) -> RenderStats:
        """The render thread's numbers (from the child once a second in process mode)."""
        return self._page.stats() if self._page is not None else self._stats

    def stop(self) -> None:
        """Stop the page (idempotent)."""
        if self._page is not None:
            self._page.stop()
            self._page = None
        self._stop.set()
        if self._forwarder is not None:
            self._forwarder.join(timeout=5.0)
            self._forwarder = None
        if self._conn is not None:
            try:
                self._conn.send(("stop", None))
            except (OSError, EOFError, BrokenPipeError):
                pass
        self._reap()
        self._url = ""

    def __enter__(self) -> OperatorUI:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- process mode ------------------------------------------------------------------
    def _forward(self) -> None:
        """Send each new snapshot within a third of a render period (so the page's
        render tick, not this relay, is the only sampler: two unsynchronised samplers
        at render_hz in series would drop ~10 % of the snapshots); deliver commands and
        stats."""
        conn = self._conn
        assert conn is not None
        period = 1.0 / (3.0 * self.config.render_hz)
        sent: UiSnapshot | None = None
        next_send = time.perf_counter()
        while not self._stop.is_set():
            try:
                now = time.perf_counter()
                if now >= next_send:
                    snap = self._latest
                    if snap is not None and snap is not sent:
                        conn.send(("snap", snap))
                        sent = snap
                    with self._map_lock:
                        upd, self._map = self._map, None
                    if upd is not None:
                        conn.send(("map", upd))
                    next_send = max(next_send + period, now)
                if conn.poll(max(next_send - time.perf_counter(), 0.0)):
                    kind, payload = conn.recv()
                    if kind == "cmd":
                        self._deliver(payload)
                    elif kind == "stats":
                        self._stats = payload
            except (EOFError, OSError, BrokenPipeError):
                if not self._stop.is_set():
                    log.error("operator page process went away")
                return

    def _deliver(self, cmd: Command) -> None:
        try:
            self._on_command(cmd)
        except Exception:
            log.exception("on_command raised for %s", cmd)

    def _reap(self) -> None:
        if self._proc is not None:
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5.0)
            self._proc = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None


def _page_process(config: UiConfig, workspace: Workspace, conn: Connection,
                  log_level: int) -> None:
    """Child process: run the page, feed it snapshots from the pipe, send commands back.
    Exits when told to, or when the parent's end of the pipe closes."""
    # Ctrl-C reaches the whole process group: let the master decide when to stop us
    # (stop() or its end of the pipe closing).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=log_level, format="%(asctime)s %(name)s %(message)s")
    lock = threading.Lock()

    def send(kind: str, payload: object) -> None:
        with lock:
            try:
                conn.send((kind, payload))
            except (OSError, BrokenPipeError):
                pass

    try:
        page = OperatorPage(config, workspace, lambda cmd: send("cmd", cmd))
        url = page.start()
    except Exception as exc:  # report, then exit
        send("error", repr(exc))
        return
    send("url", url)
    last_stats = time.monotonic()
    try:
        while True:
            if conn.poll(0.25):
                kind, payload = conn.recv()
                if kind == "snap":
                    page.publish(payload)
                elif kind == "map":
                    page.publish_map(payload)
                elif kind == "stop":
                    break
            if time.monotonic() - last_stats >= 1.0:
                send("stats", page.stats())
                last_stats = time.monotonic()
    except (EOFError, OSError):
        pass  # the master went away
    finally:
        page.stop()
