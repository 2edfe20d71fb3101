"""``python -m master.record.replay FILE.mcap``: the operator page, played back from a flight log.

The flight recorder (:mod:`master.record.recorder`, ``--record`` or the page's *Record* switch)
keeps what the page shows: the virtual drone, the phantom (the slave's reports mapped
into V), the error e = ξ_v − ξ_r,v, the sticks and the pilot, the link statistics, the
reference path and the click-to-fly target. The replay serves the same page
(:class:`master.ui.page.OperatorPage`) and feeds it, for the replay time t, the
snapshot the master would have published then: on every channel the newest message
with t_s ≤ t (as it was live: the phantom is the last report received). The rotor
speeds, not recorded, are recomputed from the recorded thrust and torque with the
mixing (2.59), as the live page does.

A *Replay* folder on the page has the time slider, *Play / pause* (key P) and the speed.
A seek (the slider, or the end of the log) rebuilds the trails and panel (D) from the
samples before t, so every panel is drawn as it was live at that instant. The flight
controls are hidden: a recording cannot be commanded.

    python -m master.record.replay build/run.mcap [--port 8080] [--speed 1] [--start S]
                                           [--paused] [--config FILE]

The workspace and the vehicle come from the config the flight used (file path and
``--set`` overrides are in the log's metadata; ``--config`` replaces the file).

The occupancy map (``/map/delta``, :mod:`master.record.map_log`) is shown as it was at t:
its newest keyframe before t and the changes after it; a seek sends the page only the
tiles that differ from what it shows (the colouring of the flight's ``[map]``; by age,
counted from when each voxel became occupied in the log).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from common.config import DEFAULT_CONFIG, ConfigError, ConfigFile
from common.control.workspace import Workspace
from common.maths.frames import vector_v_to_r
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.protocols import RotorMixer
from common.models.rotors import Mixer
from master.map import MapConfig, MapPainter
from master.record.map_log import MapTrack
from master.record.recorder import read_log
from master.ui.config import UiConfig
from master.ui.snapshot import LinkState, LinkStatus, UiSnapshot

log = logging.getLogger("master.record.replay")

SPEEDS: dict[str, float] = {"0.25×": 0.25, "0.5×": 0.5, "1×": 1.0, "2×": 2.0, "4×": 4.0,
                            "8×": 8.0}


class Track:
    """One channel: its messages in time order and their stamps, looked up by time."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        rows = sorted((r for r in rows if r.get("t_s") is not None), key=lambda r: r["t_s"])
        self.rows = rows
        self.t = np.array([float(r["t_s"]) for r in rows])

    def __len__(self) -> int:
        return len(self.rows)

    def index(self, t_s: float) -> int:
        """Index of the newest message with t_s ≤ ``t_s`` (−1 before the first)."""
        return int(np.searchsorted(self.t, t_s, side="right")) - 1

    def at(self, t_s: float) -> dict[str, Any] | None:
        i = self.index(t_s)
        return self.rows[i] if i >= 0 else None

    def vectors(self, key: str, t_s: Array) -> Array:
        """``key`` (a 3-vector) of the newest message at each time, NaN before the first."""
        out = np.full((len(t_s), 3), np.nan)
        if not self.rows:
            return out
        idx = np.searchsorted(self.t, t_s, side="right") - 1
        vals = np.array([r.get(key) if r.get(key) is not None else [np.nan] * 3
                         for r in self.rows], dtype=float)
        ok = idx >= 0
        out[ok] = vals[idx[ok]]
        return out


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``session`` metadata record of a flight log ({} if it has none)."""
    with Path(path).open("rb") as fh:
        for m in make_reader(fh).iter_metadata():
            if m.name == "session":
                return dict(m.metadata)
    return {}


@dataclass(frozen=True)
class ReplaySettings:
    workspace: Workspace
    mixer: Mixer
    ui: UiConfig
    map: MapConfig = field(default_factory=MapConfig)


def settings_for(path: str | Path, config: str | None = None) -> ReplaySettings:
    """Workspace, mixer and page settings of the flight (its config and overrides)."""
    meta = read_metadata(path)
    cfg_path = Path(config or meta.get("config") or DEFAULT_CONFIG)
    if not cfg_path.exists():
        log.warning("config %s of the flight not found; using %s", cfg_path, DEFAULT_CONFIG)
        cfg_path = Path(DEFAULT_CONFIG)
    cf = ConfigFile.load(cfg_path)
    try:
        overrides = json.loads(meta.get("overrides", "[]"))
        cf = cf.with_overrides([o for o in overrides if not o.startswith(("link.", "ui."))])
    except (json.JSONDecodeError, ConfigError) as exc:
        log.warning("overrides of the flight not applied (%s)", exc)
    params = QuadParams.from_section(cf.section("vehicle"))
    return ReplaySettings(Workspace.from_section(cf.section("workspace")),
                          Mixer(params.rotors),
                          UiConfig.from_section(cf.section("ui", required=False)),
                          MapConfig.from_file(cf))


class FlightLog:
    """A recorded flight, as the snapshots the page was shown."""

    def __init__(self, path: str | Path, mixer: RotorMixer | None = None) -> None:
        self.path = Path(path)
        topics = read_log(self.path)
        self.virtual = Track(topics.get("/virtual/state", []))
        if not len(self.virtual):
            raise ValueError(f"{self.path}: no /virtual/state messages: not a flight log of "
                             f"python -m master --record")
        self.real = Track(topics.get("/real/state", []))
        self.error = Track(topics.get("/error/position", []))
        self.sticks = Track(topics.get("/pilot/sticks", []))
        self.link = Track(topics.get("/link/stats", []))
        self.reference = Track(topics.get("/pilot/reference", []))
        self.events = Track(topics.get("/events", []))
        self.map = MapTrack(topics.get("/map/delta", []))
        self.training = not len(self.real) and not len(self.link)
        self.mixer = mixer
        self.t0 = float(self.virtual.t[0])
        self.t1 = float(self.virtual.t[-1])
        self._ref_arrays: dict[int, tuple[Array | None, Array | None]] = {}

    @property
    def duration_s(self) -> float:
        return self.t1 - self.t0

    def rotor_speeds(self, v: dict[str, Any]) -> Array:
        """ω_1…ω_4 for the recorded wrench (as :meth:`VirtualDrone.rotor_speeds`)."""
        if self.mixer is None or not v.get("armed"):
            return np.zeros(4)
        tau_r = vector_v_to_r(np.array(v.get("torque_Nm") or [0.0, 0.0, 0.0], dtype=float))
        return self.mixer.speeds_of(self.mixer.forces_for(float(v.get("thrust_N") or 0.0),
                                                          tau_r))

    def _reference_at(self, t_s: float) -> tuple[Array | None, Array | None]:
        i = self.reference.index(t_s)
        if i < 0:
            return None, None
        if i not in self._ref_arrays:
            r = self.reference.rows[i]
            path = None if r.get("path") is None else np.array(r["path"], dtype=float)
            tgt = None if r.get("target") is None else np.array(r["target"], dtype=float)
            self._ref_arrays[i] = (path if path is not None and len(path) >= 2 else None, tgt)
        return self._ref_arrays[i]

    def link_status(self, t_s: float, real: dict[str, Any] | None) -> LinkStatus:
        if self.training:
            return LinkStatus("training")
        ls = self.link.at(t_s)
        state: LinkState = "waiting" if real is None else "up"
        recorded = None if ls is None else ls.get("state")
        if recorded == "up" or recorded == "down" or recorded == "waiting":
            state = recorded
        if ls is None:
            return LinkStatus(state, None, None, None,
                              None if real is None else real.get("ref_age_ms"))
        return LinkStatus(state, ls.get("rtt_ms_p50"), ls.get("loss_ratio"),
                          ls.get("one_way_ms_p50"),
                          None if real is None else real.get("ref_age_ms"))

    def snapshot_at(self, t_s: float, hint: str | None = None) -> UiSnapshot:
        """The page's snapshot at replay time ``t_s`` (clamped to the log)."""
        t = min(max(t_s, self.t0), self.t1)
        v = self.virtual.at(t)
        assert v is not None
        r = self.real.at(t)
        e = self.error.at(t)
        st = self.sticks.at(t)
        path, target = self._reference_at(t)
        return UiSnapshot(
            t_s=t,
            virtual_position=v["position"],
            virtual_attitude=v["attitude"],
            rotor_speeds=self.rotor_speeds(v),
            thrust_n=float(v.get("thrust_N") or 0.0),
            phantom_position=None if r is None else r["position_v"],
            phantom_attitude=None if r is None else r["attitude_v"],
            position_error=(None if e is None or r is None else
                            np.array([e["x"], e["y"], e["z"]], dtype=float)),
            link=self.link_status(t, r),
            slave_mode="no slave" if self.training else
            ("unknown" if r is None else str(r.get("mode", "unknown"))),
            failsafe="none" if r is None else str(r.get("failsafe", "none")),
            pilot="hover" if st is None else str(st.get("pilot", "hover")),
            reference_path=path,
            target=target,
            hint=hint,
        )

    def history(self, t_s: float, window_s: float, rate_hz: float,
                trail_window_s: float = 120.0) -> tuple[Array, Array, Array, Array]:
        """(t, ξ_v, ξ_r,v, e) at ``rate_hz`` before ``t_s`` — the trails' samples over the
        last ``trail_window_s``, the error's over the last ``window_s`` (NaN outside)."""
        t = min(max(t_s, self.t0), self.t1)
        start = max(self.t0, t - max(window_s, trail_window_s))
        ts = np.arange(start, t, 1.0 / rate_hz)
        pv = self.virtual.vectors("position", ts)
        pp = self.real.vectors("position_v", ts)
        err = np.full((len(ts), 3), np.nan)
        if len(self.error):
            idx = np.searchsorted(self.error.t, ts, side="right") - 1
            vals = np.array([[r["x"], r["y"], r["z"]] for r in self.error.rows], dtype=float)
            ok = (idx >= 0) & (ts >= t - window_s)
            err[ok] = vals[idx[ok]]
        return ts, pv, pp, err


class ReplayPlayer:
    """Replay time, play/pause and speed; the page's *Replay* folder drives it.

    :meth:`step` (called at the page's render rate by :meth:`run`) advances the time
    when playing and publishes the snapshot; a seek rebuilds the page's histories."""

    def __init__(self, flight: FlightLog, page: Any, *, speed: float = 1.0,
                 start_s: float | None = None, playing: bool = True,
                 map_config: MapConfig | None = None) -> None:
        self.flight = flight
        mc = map_config or MapConfig()
        g = flight.map.geometry
        self._painter = (None if g is None else
                         MapPainter(g, mc.color_by, mc.age_full_s, mc.draw_floor_and_ceiling,
                                    mc.top_band_m))
        self._map_version: tuple[int, slice] | None = None
        self._map_shown = False
        self.page = page
        self.speed = speed
        self.t = flight.t0 if start_s is None else min(max(start_s, flight.t0), flight.t1)
        self.playing = playing
        self._seek: float | None = self.t
        self._lock = threading.Lock()
        self._last_wall: float | None = None
        self._slider: Any = None
        self._play: Any = None
        self.stop = threading.Event()

    # -- controls (viser callbacks, any thread) ----------------------------------------
    def seek(self, t_s: float) -> None:
        with self._lock:
            self._seek = float(t_s)

    def toggle(self) -> None:
        with self._lock:
            if not self.playing and self.t >= self.flight.t1 - 1e-6:
                self._seek = self.flight.t0  # play again from the start
            self.playing = not self.playing

    def set_speed(self, speed: float) -> None:
        self.speed = float(speed)

    def build_gui(self) -> None:
        """The *Replay* folder, at the top of the control panel."""
        import viser

        f = self.flight
        gui = self.page.server.gui
        with gui.add_folder("Replay", order=-10.0):
            gui.add_markdown(f"<small>{f.path.name}: {f.duration_s:.1f} s"
                             f"{' (training)' if f.training else ''}</small>")
            self._slider = gui.add_slider("Time (s)", min=0.0, max=round(f.duration_s, 2),
                                          step=0.05, initial_value=round(self.t - f.t0, 2))
            self._play = gui.add_button("Pause (P)" if self.playing else "Play (P)",
                                        icon=viser.Icon.PLAYER_PLAY, color="blue")
            speed_label = next((k for k, v in SPEEDS.items() if v == self.speed), "1×")
            if self.speed not in SPEEDS.values():
                SPEEDS[f"{self.speed:g}×"] = self.speed
                speed_label = f"{self.speed:g}×"
            speed = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value=speed_label)

        @self._slider.on_update
        def _(event: Any) -> None:
            if event.client is not None:  # the operator moved it (not our own update)
                self.seek(f.t0 + float(self._slider.value))

        self._play.on_click(lambda _e: self.toggle())
        speed.on_update(lambda _e: self.set_speed(SPEEDS.get(speed.value, 1.0)))
        cmd = gui.add_command("Play / pause", hotkey="P",
                              description="Play or pause the replay")
        cmd.on_trigger(lambda _e: self.toggle())
        self.page.set_controls_enabled(False)

    # -- the clock ---------------------------------------------------------------------
    def hint(self) -> str:
        f = self.flight
        state = "playing" if self.playing else "paused"
        return (f"Replay of {f.path.name}: {self.t - f.t0:.1f} s of {f.duration_s:.1f} s, "
                f"{self.speed:g}×, {state}. Move the time slider to jump, P to play/pause.")

    def step(self, now: float | None = None) -> UiSnapshot:
        """Advance (if playing), publish the snapshot of the replay time; return it."""
        now = time.monotonic() if now is None else now
        f = self.flight
        with self._lock:
            seek, self._seek = self._seek, None
            dt = 0.0 if self._last_wall is None else now - self._last_wall
            self._last_wall = now
            if seek is not None:
                self.t = min(max(seek, f.t0), f.t1)
            elif self.playing:
                self.t = min(self.t + dt * self.speed, f.t1)
                if self.t >= f.t1:
                    self.playing = False
        snap = f.snapshot_at(self.t, self.hint())
        if seek is not None:
            cfg = self.page.config
            ts, pv, pp, err = f.history(self.t, cfg.error_window_s, cfg.render_hz)
            from master.ui.page import PageHistory

            self.page.replace_history(PageHistory(snap, ts, pv, pp, err))
        else:
            self.page.publish(snap)
        self._step_map(float(snap.virtual_position[1]))
        self._sync_gui()
        return snap

    def _step_map(self, height_m: float) -> None:
        """The map at the replay time, sent as the tiles that changed; the top views'
        band around the virtual drone's height ``height_m`` (V y = R z)."""
        p = self._painter
        if p is None:
            return
        at = self.flight.map.states_at(self.t)
        if at is None:
            if self._map_shown:
                self.page.publish_map(None)
                p.forget()
                self._map_shown, self._map_version = False, None
            return
        version = (self.flight.map.version, p.band(height_m))
        if version == self._map_version and p.color_by != "age":
            return
        self._map_version = version
        update = p.paint(self.t, *at, height_m=height_m)
        if update is not None:
            self.page.publish_map(update)
            self._map_shown = True

    def _sync_gui(self) -> None:
        if self._slider is not None:
            v = round(self.t - self.flight.t0, 2)
            if abs(float(self._slider.value) - v) >= 0.1 or self.t >= self.flight.t1:
                self._slider.value = v
        if self._play is not None:
            label = "Pause (P)" if self.playing else "Play (P)"
            if self._play.label != label:
                self._play.label = label

    def run(self) -> None:
        period = 1.0 / self.page.config.render_hz
        while not self.stop.wait(period):
            try:
                self.step()
            except Exception:
                log.exception("replay step failed")


def snapshot_state(snap: UiSnapshot) -> dict[str, Any]:
    """The snapshot as plain numbers (for ``--dump`` and tests)."""
    return {"t_s": snap.t_s, "virtual_position": snap.virtual_position.tolist(),
            "phantom_position": None if snap.phantom_position is None
            else snap.phantom_position.tolist(),
            "position_error": None if snap.position_error is None
            else snap.position_error.tolist(),
            "slave_mode": snap.slave_mode, "link": snap.link.state, "pilot": snap.pilot}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m master.record.replay",
                                 description="Serve the operator page from a flight log.")
    ap.add_argument("log", metavar="FILE.mcap", help="a flight log (master --record)")
    ap.add_argument("--port", type=int, default=None, help="page port (default: [ui] port)")
    ap.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1)")
    ap.add_argument("--start", type=float, default=0.0, metavar="S",
                    help="start S seconds into the log")
    ap.add_argument("--paused", action="store_true", help="start paused")
    ap.add_argument("--config", default=None, help="config file (default: the flight's)")
    ap.add_argument("--dump", type=float, default=None, metavar="S",
                    help="print the snapshot S seconds into the log as JSON and exit")
    ap.add_argument("--log-level", default="INFO",
                    choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not args.speed > 0:
        print("replay: --speed must be > 0", file=sys.stderr)
        return 2
    try:
        st = settings_for(args.log, args.config)
        flight = FlightLog(args.log, st.mixer)
    except (OSError, ValueError, ConfigError, McapError) as exc:
        print(f"replay: cannot read {args.log}: {exc} (a flight log of python -m master "
              f"--record is expected)", file=sys.stderr)
        return 2
    if args.dump is not None:
        print(json.dumps(snapshot_state(flight.snapshot_at(flight.t0 + args.dump))))
        return 0
    from master.ui.page import OperatorPage

    ui = replace(st.ui, separate_process=False, title=f"Replay: {flight.path.name}",
                 **({} if args.port is None else {"port": args.port}))
    page = OperatorPage(ui, st.workspace, lambda cmd: log.info(
        "replay: %s ignored (a recording cannot be commanded)", cmd.name))
    url = page.start()
    player = ReplayPlayer(flight, page, speed=args.speed, start_s=flight.t0 + args.start,
                          playing=not args.paused, map_config=st.map)
    player.build_gui()
    print(f"replay: {flight.path} ({flight.duration_s:.1f} s"
          f"{', training' if flight.training else ''})", flush=True)
    print(f"UI: {url}", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: player.stop.set())
    try:
        player.run()
    except KeyboardInterrupt:
        pass
    finally:
        page.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
