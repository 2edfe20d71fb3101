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
"""

from __future__ import annotations

import html
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import viser

from common.control.workspace import Workspace
from common.maths.quaternion import IDENTITY, Array
from master.ui.config import UiConfig
from master.ui.errorplot import ErrorAxis, error_axes, error_axis, error_scales
from master.ui.fpv import FirstPersonHud, first_person_pose
from master.ui.history import ErrorHistory, Trail
from master.ui.scene import (
    DroneNodes,
    add_ground_marks,
    add_phantom,
    add_predicted,
    add_reference,
    add_target,
    add_trails,
    add_virtual_drone,
    add_workspace,
    place_ground_mark,
    polyline_segments,
    spin,
)
from master.ui.snapshot import PILOT_SOURCES, Command, CommandName, UiSnapshot
from master.ui.topview import (
    TopViewScene,
    TopViewWindow,
    heading_xz,
    render_background,
    render_top_view,
)

log = logging.getLogger(__name__)

CAMERA_MODES: dict[str, str] = {
    "chase": "Chase (behind drone)",
    "fpv": "First person (on the drone)",
    "free": "Free orbit",
    "top-follow": "Top view (follow)",
    "top-fixed": "Top view (workspace)",
}
"""Per-tab camera modes of the 3D canvas: key → label in the *Camera* dropdown."""

Hotkey = Literal["T", "L", "H", "R", "C"]
"""The keys the page binds (each one of viser's hotkey names)."""

HOTKEYS: dict[CommandName, Hotkey] = {"takeoff": "T", "land": "L", "hold": "H", "resume": "R"}
"""Command → key. Chosen away from the viewer's camera keys (W A S D Q E, arrows)."""
CAMERA_HOTKEY: Hotkey = "C"
"""Cycles this tab's camera mode (chase → first person → free → top follow → top
workspace)."""

_LINK_COLOURS = {"up": "#2f9e44", "waiting": "#e8a100", "down": "#e03131",
                 "training": "#7048e8"}


@dataclass(frozen=True)
class RenderStats:
    """What the render thread measured about itself (server side)."""

    frames: int
    """Render ticks since start."""
    rate_hz: float
    """Achieved tick rate over the recent window."""
    mean_tick_ms: float
    """Mean work per tick (scene + cameras + images when due), ms."""
    max_tick_ms: float
    image_frames: int
    """Top-view/plot refreshes since start."""
    mean_image_ms: float
    """Mean cost of one refresh of both top views and the error plot, ms."""
    clients: int
    snapshots_seen: int
    """Distinct snapshots the render thread has drawn."""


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


@dataclass
class _ClientView:
    client: viser.ClientHandle
    mode: str
    heading: Array = field(default_factory=lambda: np.array([1.0, 0.0]))
    applied_fixed: bool = False
    dropdown: Any = None
    hud: FirstPersonHud | None = None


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
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._views: dict[int, _ClientView] = {}
        self._views_lock = threading.Lock()
        self._pending_target: Array | None = None
        self._url = ""
        # render-thread state
        self._trail_v = Trail(config.trail_points, config.trail_step_m)
        self._trail_p = Trail(config.trail_points, config.trail_step_m)
        self._errors = ErrorHistory(config.error_window_s, config.render_hz, width=5)
        self._ticks: deque[float] = deque(maxlen=300)
        self._tick_starts: deque[float] = deque(maxlen=300)
        self._image_costs: deque[float] = deque(maxlen=100)
        self._frames = 0
        self._image_frames = 0
        self._snapshots_seen = 0
        self._clear_trails = False
        self._trail_versions = [-1, -1]
        self._history: PageHistory | None = None
        self._history_lock = threading.Lock()

    # -- public API ----------------------------------------------------------------
    @property
    def url(self) -> str:
        """The URL served (empty before :meth:`start`)."""
        return self._url

    @property
    def server(self) -> viser.ViserServer:
        """The underlying viser server (for tests and advanced use)."""
        if self._server is None:
            raise RuntimeError("OperatorPage.start() has not been called")
        return self._server

    def start(self) -> str:
        """Serve the page and start the render thread; return the URL actually served
        (viser moves to the next free port when the requested one is taken)."""
        if self._server is not None:
            return self._url
        cfg = self.config
        server = viser.ViserServer(host=cfg.host, port=cfg.port, label=cfg.title, verbose=False)
        self._server = server
        self._build(server)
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
        for b in self._buttons.values():
            b.visible = enabled
        self._pilot.disabled = not enabled
        self._record.disabled = not enabled

    def _take_history(self) -> UiSnapshot | None:
        """Render thread: apply a pending :meth:`replace_history`; its snapshot or None."""
        with self._history_lock:
            h, self._history = self._history, None
        if h is None:
            return None
        cfg = self.config
        self._trail_v = Trail(cfg.trail_points, cfg.trail_step_m)
        self._trail_p = Trail(cfg.trail_points, cfg.trail_step_m)
        self._errors = ErrorHistory(cfg.error_window_s, cfg.render_hz,
                                    width=self._errors.width)
        for k, t in enumerate(h.t_s):
            self._trail_v.add(h.virtual[k])
            if np.all(np.isfinite(h.phantom[k])):
                self._trail_p.add(h.phantom[k])
            e = h.error[k]
            if not np.all(np.isfinite(e)):
                self._errors.add(float(t), None)
            else:  # as _update_trails: e, ‖e‖ and (no prediction recorded) ‖e‖ again
                n = float(np.linalg.norm(e))
                self._errors.add(float(t), (*e, n, n)[:self._errors.width])
        self._trail_versions = [-1, -1]
        return h.snapshot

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
        starts = list(self._tick_starts)
        rate = ((len(starts) - 1) / (starts[-1] - starts[0])
                if len(starts) > 1 and starts[-1] > starts[0] else 0.0)
        ticks = list(self._ticks) or [0.0]
        imgs = list(self._image_costs) or [0.0]
        return RenderStats(self._frames, rate, 1e3 * float(np.mean(ticks)),
                           1e3 * float(np.max(ticks)), self._image_frames,
                           1e3 * float(np.mean(imgs)), len(self._views), self._snapshots_seen)

    def __enter__(self) -> OperatorPage:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- commands ------------------------------------------------------------------
    def _emit(self, cmd: Command) -> None:
        log.info("operator command %s", cmd)
        try:
            self._on_command(cmd)
        except Exception:
            log.exception("on_command raised for %s", cmd)

    @staticmethod
    def _client_id(event: viser.GuiEvent[Any] | viser.CommandEvent) -> int | None:
        return None if event.client is None else event.client.client_id

    # -- page construction -----------------------------------------------------------
    def _build(self, server: viser.ViserServer) -> None:
        cfg, ws = self.config, self.workspace
        server.gui.configure_theme(show_share_button=False, dark_mode=cfg.dark_mode,
                                   control_width="medium", show_logo=False,
                                   brand_color=(28, 100, 220))
        scene = server.scene
        scene.set_up_direction("+y")
        # Software WebGL (no GPU) renders several times faster without shadows and
        # without the HDRI environment light; both are configurable.
        scene.configure_default_lights(True, cast_shadow=cfg.shadows)
        # type: ignore: a str that UiConfig checked against ENVIRONMENTS, viser's names
        scene.configure_environment_map(None if cfg.environment == "none"
                                        else cfg.environment)  # type: ignore[arg-type]
        if cfg.environment == "none":  # without the HDRI, light the scene from the sky
            scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255),
                                       ground_color=(170, 165, 160), intensity=1.6)
        scene.world_axes.visible = False
        add_workspace(scene, ws)
        self._drone: DroneNodes = add_virtual_drone(scene, cfg.arm_scale_m)
        self._phantom = add_phantom(scene)
        self._fleet_phantoms: dict[str, viser.FrameHandle] = {}
        self._predicted = add_predicted(scene)
        self._trail_handles = add_trails(scene)
        self._reference = add_reference(scene)
        self._target = add_target(scene, float(ws.room.lo[1]))
        self._ground = add_ground_marks(scene)
        self._ref_shown: Array | None = None
        self._target_shown: Array | None = None
        room = ws.room
        c = room.center
        server.initial_camera.position = (float(c[0] - 0.8 * room.size[0]),
                                          float(room.lo[1] + 0.9 * room.size[1] + 1.0),
                                          float(c[2] + 0.8 * room.size[2]))
        server.initial_camera.look_at = (float(c[0]), float(room.lo[1] + 0.5), float(c[2]))

        self._build_views_panel(server)
        self._build_controls(server)
        scene.on_click()(self._on_scene_click)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    def _build_views_panel(self, server: viser.ViserServer) -> None:
        cfg, ws = self.config, self.workspace
        n = cfg.image_px
        self._fixed_window = TopViewWindow.fitting(ws.room, n)
        self._fixed_bg = render_background(self._fixed_window, ws)
        blank = np.full((n, n, 3), 240, dtype=np.uint8)
        panel = server.gui.add_panel()
        self._views_panel = panel
        with panel.add_tab("Views"):
            self._img_follow = server.gui.add_image(
                blank, label="(B) Top view following the drone", format="jpeg",
                jpeg_quality=85)
            self._img_fixed = server.gui.add_image(
                blank, label="(C) Top view of the workspace", format="jpeg", jpeg_quality=85)
            server.gui.add_markdown(
                "**(D) Position error** e = ξ<sub>v</sub> − ξ<sub>r</sub> (V frame)")
            zeros = np.zeros(2)
            ax0 = error_axis(zeros)
            self._plot = server.gui.add_uplot(
                (np.array([-cfg.error_window_s, 0.0]), zeros, zeros, zeros, zeros, zeros),
                (
                    {"label": "t (s)"},
                    {"label": "e_x", "stroke": "#d9480f", "width": 2},
                    {"label": "e_y", "stroke": "#2f9e44", "width": 2},
                    {"label": "e_z", "stroke": "#1c64dc", "width": 2},
                    {"label": "‖e‖ phantom", "stroke": "#495057", "width": 1.5},
                    {"label": "‖e‖ predicted phantom", "stroke": "#783ceb", "width": 1.5,
                     "dash": (6.0, 4.0)},
                ),
                scales=error_scales(ax0, cfg.error_window_s),
                axes=error_axes(ax0),
                height=190,
            )
            self._err_norm = server.gui.add_text("‖e‖", "—", disabled=True)
            self._axis: ErrorAxis | None = ax0
            self._err_pred = server.gui.add_text("‖e‖ predicted", "—", disabled=True)
            server.gui.add_markdown(
                "<small>‖e‖ against the phantom (the real drone one down-link delay ago); "
                "‖e‖ predicted against the predicted phantom (the real drone now, violet "
                "outline).</small>")
        panel.dock_left()
        panel.set_width(max(n + 40, 300))

    def _build_controls(self, server: viser.ViserServer) -> None:
        cfg, gui = self.config, server.gui
        self._banner = gui.add_html(self._banner_html(None))
        with gui.add_folder("Status"):
            self._status = gui.add_html(status_html(None))
        with gui.add_folder("Flight"):
            b_arm = gui.add_button("Arm", color="green", icon=viser.Icon.POWER)
            b_disarm = gui.add_button("Disarm", color="red", icon=viser.Icon.PLUG_CONNECTED_X)
            b_take = gui.add_button("Take off (T)", color="blue", icon=viser.Icon.ARROW_BAR_UP)
            b_land = gui.add_button("Land (L)", color="orange", icon=viser.Icon.ARROW_BAR_DOWN)
            b_hold = gui.add_button("Hold (H)", color="gray", icon=viser.Icon.PLAYER_PAUSE)
            b_resume = gui.add_button("Resume (R)", color="teal", icon=viser.Icon.PLAYER_PLAY)
            self._buttons: dict[CommandName, viser.GuiButtonHandle] = {
                "arm": b_arm, "disarm": b_disarm, "takeoff": b_take, "land": b_land,
                "hold": b_hold, "resume": b_resume}
            for name, btn in self._buttons.items():
                btn.on_click(self._button_cb(name))
            # with a fleet: which vehicle the buttons above command (options filled in
            # from the first snapshot that has a fleet)
            self._vehicle = gui.add_dropdown("Commands to", ("all",), initial_value="all",
                                             visible=False)
            labels = tuple(PILOT_SOURCES.values())
            self._pilot = gui.add_dropdown("Pilot", labels, initial_value=PILOT_SOURCES["hover"])
            self._pilot.on_update(self._on_pilot)
            room = self.workspace.room
            lo_y, hi_y = float(room.lo[1]) + 0.2, float(room.hi[1]) - 0.2
            self._goto_alt = gui.add_slider(
                "Click-to-fly altitude (m)", min=lo_y, max=hi_y, step=0.05,
                initial_value=float(np.clip(cfg.goto_altitude_m, lo_y, hi_y)))
            gui.add_markdown("<small>Click-to-fly: click a point on the floor in the 3D "
                             "view; the drone flies there at this altitude.</small>")
        with gui.add_folder("Recording"):
            self._record = gui.add_checkbox("Record", False)
            self._record.on_update(self._on_record)
            self._rec_path = gui.add_text("Log", "—", disabled=True)
        self._view_folder = gui.add_folder("View")
        with self._view_folder:
            self._show_trails = gui.add_checkbox("Trails", True)
            self._show_predicted = gui.add_checkbox(
                "Predicted phantom", True,
                hint="The real drone now, forecast from its last report over the "
                     "down-link delay (violet outline)")
            clear = gui.add_button("Clear trails", icon=viser.Icon.ERASER)
            clear.on_click(lambda _e: setattr(self, "_clear_trails", True))
        for name, key in HOTKEYS.items():
            cmd = gui.add_command(self._buttons[name].label.split(" (")[0], hotkey=key,
                                  description=f"Send {name} to the drone")
            cmd.on_trigger(self._hotkey_cb(name))
        with gui.add_folder("Keyboard shortcuts"):
            gui.add_html(shortcut_legend_html())
        cam = gui.add_command("Cycle camera", hotkey=CAMERA_HOTKEY,
                              description="Chase → first person → free orbit → top "
                                          "(follow) → top (workspace)")
        cam.on_trigger(self._cycle_camera)

    def _target_vehicle(self) -> str | None:
        v = self._vehicle.value
        return None if v == "all" else v

    def _button_cb(self, name: CommandName
                   ) -> Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None]:
        def cb(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            self._emit(Command(name, source="button", client_id=self._client_id(event),
                               vehicle=self._target_vehicle()))
        return cb

    def _hotkey_cb(self, name: CommandName) -> Callable[[viser.CommandEvent], None]:
        def cb(event: viser.CommandEvent) -> None:
            self._emit(Command(name, source="hotkey", client_id=self._client_id(event),
                               vehicle=self._target_vehicle()))
        return cb

    def _on_pilot(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        if event.client is None:  # set by the server to mirror the snapshot
            return
        label = self._pilot.value
        name = next((k for k, v in PILOT_SOURCES.items() if v == label), label)
        self._emit(Command("pilot", pilot=name, source="dropdown",
                           client_id=self._client_id(event)))

    def _on_record(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        if event.client is None:
            return
        self._emit(Command("record", on=bool(self._record.value), source="checkbox",
                           client_id=self._client_id(event)))

    def _on_scene_click(self, event: viser.SceneClickEvent) -> None:
        hit = floor_hit(event.ray_origin, event.ray_direction, float(self.workspace.room.lo[1]))
        if hit is None:
            return
        room = self.workspace.room
        if not (room.lo[0] <= hit[0] <= room.hi[0] and room.lo[2] <= hit[2] <= room.hi[2]):
            log.info("click at (%.2f, %.2f) is outside the workspace; ignored", hit[0], hit[2])
            return
        alt = float(self._goto_alt.value)
        self._pending_target = np.array([hit[0], alt, hit[2]])
        self._emit(Command("goto", target_xz=(float(hit[0]), float(hit[2])), altitude_m=alt,
                           source="click", client_id=event.client_id))

    def _on_connect(self, client: viser.ClientHandle) -> None:
        view = _ClientView(client, "chase")
        with self._view_folder:
            dd = client.gui.add_dropdown("Camera", tuple(CAMERA_MODES.values()),
                                         initial_value=CAMERA_MODES["chase"], order=-1.0)

        @dd.on_update
        def _(_event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
            key = next((k for k, v in CAMERA_MODES.items() if v == dd.value), "free")
            view.mode = key
            view.applied_fixed = False

        view.dropdown = dd
        with self._views_lock:
            self._views[client.client_id] = view

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            self._views.pop(client.client_id, None)

    def _cycle_camera(self, event: viser.CommandEvent) -> None:
        if event.client is None:
            return
        with self._views_lock:
            view = self._views.get(event.client.client_id)
        if view is None:
            return
        keys = list(CAMERA_MODES)
        self.set_camera_mode(view.client.client_id,
                             keys[(keys.index(view.mode) + 1) % len(keys)])

    def set_camera_mode(self, client_id: int, mode: str) -> None:
        """Switch one tab's 3D camera (the dropdown does the same)."""
        if mode not in CAMERA_MODES:
            raise ValueError(f"camera mode must be one of {tuple(CAMERA_MODES)}")
        with self._views_lock:
            view = self._views.get(client_id)
        if view is not None and view.dropdown is not None:
            view.dropdown.value = CAMERA_MODES[mode]

    # -- render thread -----------------------------------------------------------------
    def _run(self) -> None:
        cfg = self.config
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
            self._tick_starts.append(now)
            try:
                snap = self._take_history() or self._latest
                if snap is not None:
                    if snap is not drawn:
                        self._snapshots_seen += 1
                    self._draw_scene(snap, dt, new=snap is not drawn)
                    drawn = snap
                    self._update_cameras(snap)
                    if now >= next_image:
                        t0 = time.perf_counter()
                        self._draw_images(snap)
                        self._image_costs.append(time.perf_counter() - t0)
                        self._image_frames += 1
                        next_image = max(next_image + image_period, now)
                    if now >= next_status:
                        self._draw_status(snap)
                        next_status = max(next_status + status_period, now)
            except Exception:
                log.exception("operator UI render tick failed")
            self._frames += 1
            self._ticks.append(time.perf_counter() - now)
            next_tick = max(next_tick + period, time.perf_counter() - period)
            self._stop.wait(max(next_tick - time.perf_counter(), 0.0))

    def _draw_scene(self, snap: UiSnapshot, dt: float, new: bool) -> None:
        server = self.server
        cfg = self.config
        with server.atomic():
            root = self._drone.root
            root.position = snap.virtual_position
            root.wxyz = snap.virtual_attitude
            spin(self._drone, snap.rotor_speeds, cfg.rotor_visual_gain, dt)
            if snap.phantom_position is not None:
                self._phantom.position = snap.phantom_position
                self._phantom.wxyz = (snap.phantom_attitude if snap.phantom_attitude is not None
                                      else IDENTITY)
                self._phantom.visible = True
            else:
                self._phantom.visible = False
            for v in snap.fleet:
                h = self._fleet_phantoms.get(v.id)
                if h is None:
                    h = self._fleet_phantoms[v.id] = add_phantom(server.scene, f"/fleet/{v.id}")
                if v.position is not None:
                    h.position = v.position
                    h.wxyz = v.attitude if v.attitude is not None else IDENTITY
                h.visible = v.position is not None
            if snap.predicted_position is not None and bool(self._show_predicted.value):
                self._predicted.position = snap.predicted_position
                self._predicted.wxyz = (snap.predicted_attitude
                                        if snap.predicted_attitude is not None else IDENTITY)
                self._predicted.visible = True
            else:
                self._predicted.visible = False
            if new:
                floor_y = float(self.workspace.room.lo[1])
                place_ground_mark(server.scene, self._ground[0], "virtual",
                                  snap.virtual_position, floor_y)
                place_ground_mark(server.scene, self._ground[1], "phantom",
                                  snap.phantom_position, floor_y)
                self._update_trails(snap)
                self._update_reference(snap)
                self._update_target(snap)

    def _update_trails(self, snap: UiSnapshot) -> None:
        if self._clear_trails:
            self._trail_v.clear()
            self._trail_p.clear()
            self._clear_trails = False
        self._trail_v.add(snap.virtual_position)
        if snap.phantom_position is not None:
            self._trail_p.add(snap.phantom_position)
        e = snap.position_error
        if e is None:
            self._errors.add(snap.t_s, None)
        else:
            n = float(np.linalg.norm(e))
            p = snap.predicted_error_norm
            self._errors.add(snap.t_s, (*e, n, n if p is None else p))
        show = bool(self._show_trails.value)
        for i, (handle, trail) in enumerate(
                zip(self._trail_handles, (self._trail_v, self._trail_p), strict=True)):
            handle.visible = show and len(trail) > 1
            if show and len(trail) > 1 and self._trail_versions[i] != trail.version:
                handle.points = trail.segments().astype(np.float32)
                self._trail_versions[i] = trail.version

    def _update_reference(self, snap: UiSnapshot) -> None:
        ref = snap.reference_path
        if ref is self._ref_shown:
            return
        if ref is None:
            self._reference.visible = False
        elif self._ref_shown is None or not np.array_equal(ref, self._ref_shown):
            self._reference.points = polyline_segments(ref).astype(np.float32)
            self._reference.visible = True
        self._ref_shown = ref

    def _update_target(self, snap: UiSnapshot) -> None:
        target = snap.target if snap.target is not None else self._pending_target
        if target is None:
            self._target.visible = False
            return
        if self._target_shown is not None and np.array_equal(target, self._target_shown):
            return
        floor_y = float(self.workspace.room.lo[1])
        self._target.position = (float(target[0]), floor_y + 0.005, float(target[2]))
        goal = self.server.scene.get_handle_by_name("/target/goal")
        stem = self.server.scene.get_handle_by_name("/target/stem")
        h = float(target[1]) - floor_y
        if goal is not None:
            goal.position = (0.0, h, 0.0)
        if isinstance(stem, viser.LineSegmentsHandle):
            stem.points = np.array([[[0.0, 0.0, 0.0], [0.0, h, 0.0]]], dtype=np.float32)
        self._target.visible = True
        self._target_shown = np.array(target)

    def _update_cameras(self, snap: UiSnapshot) -> None:
        with self._views_lock:
            views = list(self._views.values())
        cfg = self.config
        for view in views:
            cam = view.client.camera
            if view.mode == "free" or cam.update_timestamp == 0.0:
                continue
            p = snap.virtual_position
            try:
                with view.client.atomic():
                    if view.mode == "fpv":
                        pose = first_person_pose(p, snap.virtual_attitude)
                        if view.hud is None:
                            view.hud = FirstPersonHud(
                                view.client, float(self.workspace.room.lo[1]))
                        view.hud.follow(pose, snap.virtual_attitude)
                        view.hud.hide_near(pose.eye, {
                            "/phantom": snap.phantom_position,
                            "/predicted": snap.predicted_position})
                        view.hud.show(True)
                        cam.up_direction = pose.up
                        cam.position = pose.eye
                        cam.look_at = pose.look_at
                    elif view.hud is not None:
                        view.hud.show(False)
                    if view.mode == "chase":
                        h = heading_xz(snap.virtual_attitude)
                        if h is not None:
                            view.heading = view.heading + 0.15 * (h - view.heading)
                            view.heading /= max(float(np.linalg.norm(view.heading)), 1e-9)
                        f = np.array([view.heading[0], 0.0, view.heading[1]])
                        set_camera(cam, p - cfg.chase_distance_m * f
                                   + np.array([0.0, cfg.chase_height_m, 0.0]), p + 0.4 * f)
                    elif view.mode == "top-follow":
                        height = 0.5 * cfg.follow_span_m / math.tan(0.5 * cam.fov)
                        set_camera(cam, p + np.array([0.0, height, 0.01 * height]), p)
                    elif view.mode == "top-fixed" and not view.applied_fixed:
                        pos, look = fixed_top_camera(self.workspace, cam.fov, cam.aspect)
                        set_camera(cam, pos, look)
                        view.applied_fixed = True
            except Exception:
                log.debug("camera update skipped", exc_info=True)

    def _draw_images(self, snap: UiSnapshot) -> None:
        cfg, ws = self.config, self.workspace
        show = bool(self._show_trails.value)
        target = snap.target if snap.target is not None else self._pending_target
        tv = TopViewScene(
            snap.virtual_position, snap.virtual_attitude, snap.phantom_position,
            snap.phantom_attitude,
            self._trail_v.points() if show and len(self._trail_v) > 1 else None,
            self._trail_p.points() if show and len(self._trail_p) > 1 else None,
            snap.reference_path, target,
            snap.predicted_position if bool(self._show_predicted.value) else None)
        follow = TopViewWindow.following(snap.virtual_position, cfg.follow_span_m, cfg.image_px)
        self._img_follow.image = render_top_view(follow, ws, tv)
        self._img_fixed.image = render_top_view(self._fixed_window, ws, tv, self._fixed_bg)
        t, e = self._errors.window()
        ok = np.all(np.isfinite(e), axis=1)
        t, e = t[ok], e[ok]
        if len(t) >= 2:
            rel = t - self._errors.last_t
            ax = error_axis(e, None if self._axis is None else self._axis.unit)
            if ax != self._axis:  # unit, range and ticks readable at any error size
                self._plot.scales = error_scales(ax, cfg.error_window_s)
                self._plot.axes = error_axes(ax)
                self._axis = ax
            k = ax.factor
            self._plot.data = (rel, *(k * e[:, j] for j in range(e.shape[1])))

    def _draw_status(self, snap: UiSnapshot) -> None:
        banner = self._banner_html(snap)
        if self._banner.content != banner:
            self._banner.content = banner
        table = status_html(snap)
        if self._status.content != table:
            self._status.content = table
        ids = ("all", *(v.id for v in snap.fleet))
        if snap.fleet and tuple(self._vehicle.options) != ids:
            self._vehicle.options = ids
            self._vehicle.visible = True
        n = snap.error_norm
        set_if_changed(self._err_norm, f"{n:.3f} m" if n is not None else
                       "— (training: no real drone)" if snap.link.state == "training" else "—")
        n = snap.predicted_error_norm
        set_if_changed(self._err_pred, "—" if n is None else f"{n:.3f} m")
        set_if_changed(self._pilot, PILOT_SOURCES.get(snap.pilot, self._pilot.value))
        set_if_changed(self._record, snap.recording is not None)
        set_if_changed(self._rec_path, snap.recording or "—")

    def _banner_html(self, snap: UiSnapshot | None) -> str:
        state = "waiting" if snap is None else snap.link.state
        colour = _LINK_COLOURS.get(state, "#868e96")
        mode = "—" if snap is None else snap.slave_mode
        fs = "none" if snap is None else snap.failsafe
        fs_colour = "#868e96" if fs in ("none", "ok", "") else "#e03131"
        rec = "" if snap is None or snap.recording is None else (
            '<span style="color:#e03131;font-weight:600">● REC</span>')
        pill = ("display:inline-block;padding:2px 8px;border-radius:10px;color:white;"
                "font-weight:600;font-size:0.8em;margin-right:4px")
        return (
            '<div style="font-family:sans-serif;font-size:0.85em;line-height:1.7;'
            'padding:2px 4px 6px 4px">'
            f'<span style="{pill};background:{colour}">LINK {state.upper()}</span>'
            f'<span style="{pill};background:#495057">MODE {mode.upper()}</span>'
            f'<span style="{pill};background:{fs_colour}">FAILSAFE {fs.upper()}</span><br>'
            f'<span style="color:#1c64dc">■</span> virtual drone&nbsp; '
            f'<span style="color:#ff8000">■</span> phantom (real drone)&nbsp; '
            f'<span style="color:#783ceb">□</span> predicted (now)&nbsp; {rec}'
            f'{hint_html(None if snap is None else snap.hint)}</div>')


# -- small pure helpers -------------------------------------------------------------------
def _ms(v: float | None, nd: int = 1) -> str:
    return "—" if v is None else f"{v:.{nd}f} ms"


def hint_html(hint: str | None) -> str:
    """The "what next" box under the status pills (empty without a hint)."""
    if not hint:
        return ""
    return ('<div data-field="Next" style="margin-top:4px;padding:4px 6px;border-radius:4px;'
            'background:#fff3bf;color:#5c3c00;line-height:1.35">'
            f'<b>➜</b> {html.escape(hint)}</div>')


def shortcut_legend_html() -> str:
    """The keyboard-shortcut legend (the page's hotkeys and the viewer's own keys)."""
    names = {"takeoff": "take off", "land": "land", "hold": "hold position",
             "resume": "resume (sticks back to the pilot)"}
    rows: list[tuple[str, str]] = [(key, names.get(cmd, cmd)) for cmd, key in HOTKEYS.items()]
    rows += [(CAMERA_HOTKEY, "next camera (" + " → ".join(
                 v.split(" (")[0].lower() for v in CAMERA_MODES.values()) + ")"),
             ("Ctrl/⌘ K", "command palette (the same commands)"),
             ("W A S D Q E, arrows", "move the camera (free orbit)"),
             ("click the floor", "click-to-fly there (at the slider's altitude)")]
    kbd = ("display:inline-block;min-width:1.3em;padding:0 4px;border:1px solid #adb5bd;"
           "border-radius:3px;font-family:monospace;text-align:center;background:#f8f9fa")
    body = "".join(f'<tr><td style="padding:1px 8px 1px 0;white-space:nowrap">'
                   f'<span style="{kbd}">{html.escape(k)}</span></td>'
                   f'<td data-key="{html.escape(k)}">{html.escape(v)}</td></tr>'
                   for k, v in rows)
    return ('<table style="font-family:sans-serif;font-size:0.8em;width:100%;'
            f'border-collapse:collapse">{body}</table>'
            '<div style="font-size:0.75em;color:#868e96">Keys act when no control has the '
            'focus (click the 3D view first). Arm has no key, on purpose.</div>')


def status_html(snap: UiSnapshot | None) -> str:
    """The status table: one labelled row per field (labels are stable for tests)."""
    if snap is None:
        rows = [("Link", "waiting"), ("RTT", "—"), ("Loss", "—"), ("Delay / ref age", "—"),
                ("One-way up / down", "—"), ("Clock offset", "—"), ("Playout H / late", "—"),
                ("Prediction horizon", "—"),
                ("Slave mode", "unknown"), ("Failsafe", "none"), ("Pilot", "—"),
                ("Recording", "off"), ("Position ξ_v", "—")]
    else:
        link = snap.link
        colour = _LINK_COLOURS.get(link.state, "#868e96")
        loss = "—" if link.loss is None else f"{100.0 * link.loss:.1f} %"
        rows = [
            ("Link", f'<b style="color:{colour}">{link.state}</b>'),
            ("RTT", _ms(link.rtt_ms)),
            ("Loss", loss),
            ("Delay / ref age", f"{_ms(link.delay_ms)} / {_ms(link.ref_age_ms)}"),
            ("One-way up / down", f"{_ms(link.one_way_up_ms)} / {_ms(link.one_way_down_ms)}"),
            ("Clock offset", _ms(link.clock_offset_ms, 2)),
            ("Playout H / late", ("off" if link.playout_ms is None else _ms(link.playout_ms))
             + ("" if link.late_fraction is None else f" / {100 * link.late_fraction:.1f} %")),
            ("Prediction horizon", _ms(link.horizon_ms)),
            ("Slave mode", f"<b>{html.escape(snap.slave_mode)}</b>"),
            ("Failsafe", html.escape(snap.failsafe)),
            ("Pilot", html.escape(PILOT_SOURCES.get(snap.pilot, snap.pilot))),
            ("Recording", "off" if snap.recording is None
             else f'<span style="color:#e03131">● {html.escape(snap.recording)}</span>'),
            ("Position ξ_v", " ".join(f"{v:+.2f}" for v in snap.virtual_position) + " m"),
        ]
        for v in snap.fleet:  # a fleet: one row per vehicle
            c = _LINK_COLOURS.get("down" if v.state == "lost" else v.state, "#868e96")
            err = "—" if v.error_m is None else f"{v.error_m:.2f} m"
            rows.append((f"Vehicle {html.escape(v.id)}",
                         f'<b style="color:{c}">{html.escape(v.state)}</b> · '
                         f"{html.escape(v.mode)} · failsafe {html.escape(v.failsafe)} · "
                         f"‖e‖ {err}" + (" · leader" if v.leader else "")))
    body = "".join(
        f'<tr><th style="text-align:left;font-weight:500;color:#868e96;padding:1px 8px 1px 0;'
        f'white-space:nowrap">{k}</th><td data-field="{k}" style="padding:1px 0">{v}</td></tr>'
        for k, v in rows)
    return ('<table style="font-family:sans-serif;font-size:0.82em;width:100%;'
            f'border-collapse:collapse">{body}</table>')


def floor_hit(origin: Any, direction: Any, floor_y: float) -> Array | None:
    """Intersection of a click ray with the floor plane y = floor_y (V), or None when the
    ray does not go down towards it."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    if d[1] >= -1e-9:
        return None
    t = (floor_y - o[1]) / d[1]
    if t <= 0:
        return None
    return o + t * d


def fixed_top_camera(workspace: Workspace, fov_y: float, aspect: float) -> tuple[Array, Array]:
    """Camera position and look-at showing the whole room from above (x right, z down)."""
    room = workspace.room
    fov_y = fov_y if fov_y > 0 else math.radians(50.0)
    aspect = aspect if aspect > 0 else 1.0
    fov_x = 2.0 * math.atan(math.tan(0.5 * fov_y) * aspect)
    need = max(0.5 * float(room.size[2]) / math.tan(0.5 * fov_y),
               0.5 * float(room.size[0]) / math.tan(0.5 * fov_x)) * 1.12
    c = room.center
    look = np.array([c[0], room.lo[1], c[2]], dtype=np.float64)
    return look + np.array([0.0, need, 0.01 * need]), look


def set_camera(cam: Any, position: Array, look_at: Array) -> None:
    cam.up_direction = (0.0, 1.0, 0.0)
    cam.position = position
    cam.look_at = look_at


def set_if_changed(handle: Any, value: Any) -> None:
    if handle.value != value:
        handle.value = value
