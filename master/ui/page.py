"""The operator web page itself: a Viser server and its render thread (Fig. 3.5).

:class:`OperatorPage` runs wherever it is constructed; :class:`master.ui.OperatorUI`
(the class the master uses) runs it either in a process of its own (default) or in a
thread of the caller's process. See :mod:`master.ui.app` for the threads and
:data:`CAMERA_MODES`, :data:`HOTKEYS` for what the operator can do.

The page: (A) the 3D canvas — per browser tab a *Camera* dropdown picks chase (behind
the virtual drone), first person (on the drone, rolling and pitching with it, with a
horizon, a pitch ladder and a boresight mark: :mod:`master.ui.fpv`), free orbit (the
camera is left to the mouse), top view following the drone, or fixed top view of the
workspace; (B) the top view following the drone and (C) the fixed top view of the
workspace as images; (D) the position error e = ξ_v − ξ_r,v per axis over the last
``error_window_s`` seconds (uPlot), its norm and the norm of the error against the
predicted phantom (the real drone now, drawn as a violet wireframe, toggled in *View*);
status (link, RTT, loss, delay, one-way delay up and down, clock offset, playout H and
late fraction, prediction horizon, slave mode, failsafe, pilot, recording) and controls
(arm, disarm, take off, land, hold, resume, pilot source, record, click-to-fly
altitude). Hotkeys: T take off, L land, H hold, R resume, C cycle this tab's camera
(W A S D Q E and the arrows stay with the viewer's camera). Click-to-fly: a plain click
on the floor sends ``Command("goto", target_xz=(x, z), altitude_m=<slider>)``.

Each of these is one panel of :mod:`master.ui.panels`; this module builds the server,
composes the panels and runs the render thread that draws them.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import viser

from common.control.workspace import Workspace
from common.maths.quaternion import Array
from master.ui.config import UiConfig
from master.ui.history import Tracks
from master.ui.map_view import MapDraw
from master.ui.panels.cameras import (
    CAMERA_MODES,
    CameraMode,
    Cameras,
    camera_mode,
    fixed_top_camera,
)
from master.ui.panels.controls import FlightControls, floor_hit
from master.ui.panels.images import TopViewImages
from master.ui.panels.keys import (
    CAMERA_HOTKEY,
    HOTKEYS,
    Hotkey,
    add_keyboard_shortcuts,
    shortcut_legend_html,
)
from master.ui.panels.status import StatusPanel, hint_html, status_html
from master.ui.panels.tracking_error import TrackingErrorPanel
from master.ui.panels.view3d import View3D
from master.ui.panels.view_options import ViewOptions
from master.ui.render_stats import RenderMeter, RenderStats
from master.ui.snapshot import Command, UiSnapshot

log = logging.getLogger(__name__)

__all__ = [  # the page, and the names the master, the replay and tests/ui take from here
    "CAMERA_HOTKEY", "CAMERA_MODES", "HOTKEYS", "CameraMode", "Hotkey", "OperatorPage",
    "PageHistory", "PagePanels", "RenderStats", "fixed_top_camera", "floor_hit", "hint_html",
    "shortcut_legend_html", "status_html",
]


@dataclass(frozen=True)
class PageHistory:
    """Samples before a snapshot (oldest first; NaN rows = no phantom / no error) from
    which the page rebuilds its trails and the error plot (:meth:`OperatorPage.
    replace_history`); at most about ``render_hz`` samples per second."""

    snapshot: UiSnapshot
    t_s: Array
    virtual: Array
    phantom: Array
    error: Array


@dataclass(frozen=True)
class PagePanels:
    """The panels of a started page."""

    view3d: View3D
    images: TopViewImages
    tracking_error: TrackingErrorPanel
    status: StatusPanel
    controls: FlightControls
    options: ViewOptions
    cameras: Cameras


class OperatorPage:
    """The page in this process. Construct, :meth:`start`, :meth:`publish` snapshots,
    receive :class:`Command` objects through ``on_command`` (called on a viser worker
    thread), :meth:`stop`."""

    def __init__(self, config: UiConfig, workspace: Workspace,
                 on_command: Callable[[Command], None]) -> None:
        self.config = config
        self.workspace = workspace
        self._on_command = on_command
        self._latest: UiSnapshot | None = None
        self._server: viser.ViserServer | None = None
        self._panels: PagePanels | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._url = ""
        # render-thread state
        self._tracks = Tracks(config.trail_points, config.trail_step_m,
                              config.error_window_s, config.render_hz)
        self._meter = RenderMeter()
        self._history: PageHistory | None = None
        self._history_lock = threading.Lock()
        self._map_pending: MapDraw | None = None  # merged updates not drawn yet
        self._map_shown: MapDraw | None = None    # the latest drawn (its raster: top views)
        self._map_clear = False
        self._map_lock = threading.Lock()

    # -- public API ----------------------------------------------------------------
    @property
    def url(self) -> str:
        """The URL served (empty before :meth:`start`)."""
        return self._url

    @property
    def tracks(self) -> Tracks:
        """The trails and the error history the render thread draws (read-only use)."""
        return self._tracks

    @property
    def server(self) -> viser.ViserServer:
        """The underlying viser server (for tests and advanced use)."""
        if self._server is None:
            raise RuntimeError("OperatorPage.start() has not been called")
        return self._server

    @property
    def panels(self) -> PagePanels:
        """The page's panels (for tests and advanced use)."""
        if self._panels is None:
            raise RuntimeError("OperatorPage.start() has not been called")
        return self._panels

    def start(self) -> str:
        """Serve the page and start the render thread; return the URL actually served
        (viser moves to the next free port when the requested one is taken)."""
        if self._server is not None:
            return self._url
        cfg = self.config
        server = viser.ViserServer(host=cfg.host, port=cfg.port, label=cfg.title, verbose=False)
        self._server = server
        self._panels = self._build(server)
        host = server.get_host()
        self._url = f"http://{host}:{server.get_port()}"
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="operator-ui-render", daemon=True)
        self._thread.start()
        log.info("operator page at %s", self._url)
        return self._url

    def publish(self, snapshot: UiSnapshot) -> None:
        """Offer the newest snapshot. O(1), lock-free, never blocks: the render thread
        picks up whatever is newest when it next ticks; older ones are simply dropped."""
        self._latest = snapshot

    def publish_map(self, update: MapDraw | None) -> None:
        """Offer an update of the occupancy map (never blocks). Updates carry only what
        changed, so none is dropped: those not drawn yet are merged. None: no map any
        more (a replay before the map's first keyframe)."""
        with self._map_lock:
            if update is None:
                self._map_pending, self._map_clear = None, True
            else:
                p = self._map_pending
                self._map_pending = update if p is None else p.merged(update)

    @property
    def map_shown(self) -> MapDraw | None:
        """The latest map update drawn (tests, the top views)."""
        return self._map_shown

    @property
    def latest(self) -> UiSnapshot | None:
        return self._latest

    def replace_history(self, history: PageHistory) -> None:
        """Draw ``history.snapshot`` next with trails and error plot rebuilt from the
        history's samples, as they were live at that instant (the replay's seek)."""
        with self._history_lock:
            self._history = history
            self._latest = history.snapshot

    def set_controls_enabled(self, enabled: bool) -> None:
        """Show or hide the flight controls (a replay has nothing to command)."""
        self.panels.controls.set_enabled(enabled)

    def set_camera_mode(self, client_id: int, mode: str) -> None:
        """Switch one tab's 3D camera (the dropdown does the same); ``mode`` is a key of
        :data:`CAMERA_MODES` (no tab before :meth:`start`)."""
        camera_mode(mode)
        if self._panels is not None:
            self._panels.cameras.set_mode(client_id, mode)

    def stop(self) -> None:
        """Stop the render thread and the web server (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def stats(self) -> RenderStats:
        return self._meter.stats(0 if self._panels is None else self._panels.cameras.tabs)

    def __enter__(self) -> OperatorPage:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- commands (viser worker threads) ------------------------------------------------
    def _emit(self, cmd: Command) -> None:
        log.info("operator command %s", cmd)
        try:
            self._on_command(cmd)
        except Exception:
            log.exception("on_command raised for %s", cmd)

    # -- page construction -----------------------------------------------------------
    def _build(self, server: viser.ViserServer) -> PagePanels:
        """The panels, in the order the page shows them."""
        cfg, ws, gui = self.config, self.workspace, server.gui
        gui.configure_theme(show_share_button=False, dark_mode=cfg.dark_mode,
                            control_width="medium", show_logo=False, brand_color=(28, 100, 220))
        view3d = View3D(server.scene, server.initial_camera, cfg, ws)
        left = gui.add_panel()
        with left.add_tab("Views"):
            images = TopViewImages(gui, cfg, ws)
            tracking_error = TrackingErrorPanel(gui, cfg.error_window_s)
        left.dock_left()
        left.set_width(max(cfg.image_px + 40, 300))
        status = StatusPanel(gui, cfg.flight_controller)
        controls = FlightControls(gui, ws.room, cfg.goto_altitude_m, self._emit)
        options = ViewOptions(gui)
        controls.add_hotkeys(gui)
        cameras = Cameras(cfg, ws, options.folder)
        add_keyboard_shortcuts(gui, cameras.cycle)
        server.scene.on_click()(controls.on_scene_click)
        server.on_client_connect(cameras.on_connect)
        server.on_client_disconnect(cameras.on_disconnect)
        return PagePanels(view3d, images, tracking_error, status, controls, options, cameras)

    # -- render thread -----------------------------------------------------------------
    def _run(self) -> None:
        cfg, panels, meter = self.config, self.panels, self._meter
        period = 1.0 / cfg.render_hz
        image_period = 1.0 / cfg.image_hz
        status_period = 1.0 / cfg.status_hz
        last = time.perf_counter()
        next_tick = last
        next_image = last
        next_status = last
        drawn: UiSnapshot | None = None
        while not self._stop.is_set():
            now = time.perf_counter()
            dt, last = now - last, now
            meter.tick_started(now)
            try:
                self._draw_map(panels)
                snap = self._take_history() or self._latest
                if snap is not None:
                    if snap is not drawn:
                        meter.snapshots_seen += 1
                    self._draw_scene(panels, snap, dt, new=snap is not drawn)
                    drawn = snap
                    panels.cameras.update(snap.virtual_position, snap.virtual_attitude,
                                          snap.phantom_position, snap.predicted_position)
                    if now >= next_image:
                        t0 = time.perf_counter()
                        self._draw_images(panels, snap)
                        meter.images_done(time.perf_counter() - t0)
                        next_image = max(next_image + image_period, now)
                    if now >= next_status:
                        self._draw_status(panels, snap)
                        next_status = max(next_status + status_period, now)
            except Exception:
                log.exception("operator UI render tick failed")
            meter.tick_done(time.perf_counter() - now)
            next_tick = max(next_tick + period, time.perf_counter() - period)
            self._stop.wait(max(next_tick - time.perf_counter(), 0.0))

    def _draw_map(self, panels: PagePanels) -> None:
        with self._map_lock:
            upd, self._map_pending = self._map_pending, None
            clear, self._map_clear = self._map_clear, False
        if clear:
            panels.view3d.clear_map()
            self._map_shown = None
        if upd is not None:
            with self.server.atomic():
                panels.view3d.draw_map(upd)
            self._map_shown = upd
            self._meter.map_updates += 1
        self._meter.map_tiles = len(panels.view3d.map_tiles)

    def _take_history(self) -> UiSnapshot | None:
        """Apply a pending :meth:`replace_history`; its snapshot or None."""
        with self._history_lock:
            h, self._history = self._history, None
        if h is None:
            return None
        self._tracks.rebuild(h.t_s, h.virtual, h.phantom, h.error)
        self.panels.view3d.forget_trails()
        return h.snapshot

    def _target(self, panels: PagePanels, snap: UiSnapshot) -> Array | None:
        """The click-to-fly target: the master's, else the floor point just clicked."""
        return snap.target if snap.target is not None else panels.controls.pending_target

    def _draw_scene(self, panels: PagePanels, snap: UiSnapshot, dt: float, new: bool) -> None:
        with self.server.atomic():
            panels.view3d.draw_bodies(snap, dt, panels.options.show_predicted)
            if new:
                tracks = self._tracks
                if panels.options.take_clear():
                    tracks.clear_trails()
                tracks.record(snap.t_s, snap.virtual_position, snap.phantom_position,
                              snap.position_error, snap.predicted_error_norm)
                panels.view3d.draw_marks(snap.virtual_position, snap.phantom_position,
                                         tracks.trails, panels.options.show_trails,
                                         snap.reference_path, self._target(panels, snap))

    def _draw_images(self, panels: PagePanels, snap: UiSnapshot) -> None:
        trails = self._tracks.trails if panels.options.show_trails else None
        panels.images.draw(snap, trails, self._target(panels, snap),
                           panels.options.show_predicted, self._map_shown)
        panels.tracking_error.draw_plot(self._tracks.errors)

    def _draw_status(self, panels: PagePanels, snap: UiSnapshot) -> None:
        panels.status.draw(snap)
        panels.tracking_error.draw_norms(snap.error_norm, snap.predicted_error_norm,
                                         training=snap.link.state == "training")
        panels.controls.draw(snap.fleet, snap.pilot, snap.recording)
