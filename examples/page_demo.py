"""Look at the operator page without the rest of the system.

    python -m examples.page_demo [--config configs/default.toml] [--port 8080] [--seconds N]

A synthetic feeder publishes snapshots at 200 Hz: the virtual drone flies a circle
(banked, heading along the path, rotors faster on the outside), the phantom follows it
0.35 s late with a little noise, the link reports a plausible RTT and loss. The feeder
reacts to the page's commands like a tiny slave would (arm → "armed", take off →
"flying", land → "landed", hold → "hold", pilot → "square" flies the scripted square,
click-to-fly → flies to the target) so buttons visibly change the reported mode.
Prints the URL on stdout as ``operator page: http://127.0.0.1:PORT``.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from common.config import DEFAULT_CONFIG, ConfigFile
from common.control.workspace import Workspace
from common.maths.quaternion import Array, from_axis_angle, qmul
from master.ui.app import CommandQueue, OperatorUI
from master.ui.config import UiConfig
from master.ui.snapshot import Command, LinkStatus, UiSnapshot

log = logging.getLogger("examples.page_demo")

HOVER_OMEGA = 270.0  # rad/s, an AR.Drone-class hover speed (display only)
PHANTOM_LAG_S = 0.35


class DemoFeeder:
    """A synthetic master: kinematic trajectories and a mode machine, no physics."""

    def __init__(self, workspace: Workspace) -> None:
        self.ws = workspace
        room = workspace.room
        self.center = room.center.copy()
        self.radius = 0.35 * float(min(room.size[0], room.size[2]))
        self.alt = float(room.lo[1]) + 1.2
        self.mode = "idle"
        self.pilot = "square"
        self.recording: str | None = None
        self.target: Array | None = None
        self.p = np.array([self.center[0] + self.radius, float(room.lo[1]), self.center[2]])
        self.yaw = 0.0
        self.history: deque[tuple[float, Array, Array]] = deque()
        self.rng = np.random.default_rng(7)
        c, r, y = self.center, 0.3 * float(min(room.size[0], room.size[2])), self.alt
        self.square = np.array([[c[0] - r, y, c[2] - r], [c[0] + r, y, c[2] - r],
                                [c[0] + r, y, c[2] + r], [c[0] - r, y, c[2] + r],
                                [c[0] - r, y, c[2] - r]])

    def handle(self, cmd: Command) -> None:
        log.info("demo got %s", cmd.name)
        if cmd.name == "arm" and self.mode in ("idle", "landed", "disarmed"):
            self.mode = "armed"
        elif cmd.name == "disarm":
            self.mode = "disarmed"
        elif cmd.name == "takeoff":
            self.mode = "flying"
        elif cmd.name == "land":
            self.mode = "landing"
        elif cmd.name == "hold":
            self.mode = "hold"
        elif cmd.name == "resume" and self.mode == "hold":
            self.mode = "flying"
        elif cmd.name == "pilot" and cmd.pilot:
            self.pilot = cmd.pilot
        elif cmd.name == "record":
            self.recording = "build/demo.mcap" if cmd.on else None
        elif cmd.name == "goto" and cmd.target_v is not None:
            self.target = cmd.target_v
            self.pilot = "click"

    def _goal(self, t: float) -> tuple[Array, float]:
        """Where the kinematic drone wants to be and its speed (m/s)."""
        room = self.ws.room
        if self.mode in ("idle", "armed", "disarmed", "landed"):
            return np.array([self.p[0], room.lo[1], self.p[2]]), 0.0
        if self.mode == "landing":
            return np.array([self.p[0], room.lo[1], self.p[2]]), 0.6
        if self.mode == "hold":
            return self.p.copy(), 0.0
        if self.pilot == "click" and self.target is not None:
            return self.target, 0.8
        if self.pilot == "square":
            s = (0.12 * t) % 4.0
            k = int(s)
            return self.square[k] + (s - k) * (self.square[k + 1] - self.square[k]), 1.0
        if self.pilot == "hover":
            return np.array([self.p[0], self.alt, self.p[2]]), 0.5
        w = 0.35  # joystick stand-in: the circle
        return np.array([self.center[0] + self.radius * math.cos(w * t), self.alt,
                         self.center[2] + self.radius * math.sin(w * t)]), 1.2

    def step(self, t: float, dt: float) -> UiSnapshot:
        goal, speed = self._goal(t)
        d = goal - self.p
        dist = float(np.linalg.norm(d))
        v = np.zeros(3)
        if dist > 1e-6 and speed > 0:
            v = d / dist * min(speed, dist / dt)
            self.p = self.p + v * dt
        if self.mode == "landing" and self.p[1] <= self.ws.room.lo[1] + 0.01:
            self.mode = "landed"
        horiz = np.array([v[0], v[2]])
        if float(np.linalg.norm(horiz)) > 0.05:
            target_yaw = math.atan2(-horiz[1], horiz[0])  # yaw about +y: x → (cos, 0, −sin)
            dyaw = (target_yaw - self.yaw + math.pi) % (2 * math.pi) - math.pi
            self.yaw += max(min(dyaw, 2.0 * dt), -2.0 * dt)
        bank = min(0.35, 0.25 * float(np.linalg.norm(horiz)))
        q = qmul(from_axis_angle([0, 1, 0], self.yaw), from_axis_angle([0, 0, 1], -bank))
        floor_y = float(self.ws.room.lo[1])
        airborne = self.mode in ("flying", "hold", "landing") or self.p[1] > floor_y + 0.02
        spinning = self.mode not in ("idle", "disarmed", "landed")
        base = HOVER_OMEGA if airborne else (120.0 if spinning else 0.0)
        omega = np.full(4, base) + (np.array([15.0, -15.0, 15.0, -15.0]) if airborne else 0.0)
        self.history.append((t, self.p.copy(), q))
        while len(self.history) > 1 and self.history[1][0] <= t - PHANTOM_LAG_S:
            self.history.popleft()
        phantom_p = phantom_q = None
        if t > 0.5:
            _, hp, phantom_q = self.history[0]
            phantom_p = hp + self.rng.normal(0.0, 0.004, 3)
        rtt = 24.0 + 4.0 * math.sin(0.7 * t)
        return UiSnapshot(
            t_s=t, virtual_position=self.p.copy(), virtual_attitude=q, rotor_speeds=omega,
            thrust_n=4.1 if airborne else 0.0, phantom_position=phantom_p,
            phantom_attitude=phantom_q,
            link=LinkStatus("up" if t > 0.5 else "waiting", rtt, 0.004, rtt / 2 + 175.0, 180.0),
            slave_mode=self.mode, failsafe="none", pilot=self.pilot, recording=self.recording,
            reference_path=self.square if self.pilot == "square" else None,
            target=self.target if self.pilot == "click" else None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m examples.page_demo",
                                 description="Operator page with a synthetic snapshot feeder.")
    ap.add_argument("--config", default=DEFAULT_CONFIG)
    ap.add_argument("--port", type=int, default=None, help="override [ui] port (0 = any free)")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after N s (0 = forever)")
    ap.add_argument("--rate", type=float, default=200.0, help="snapshot rate, Hz")
    ap.add_argument("--start-flying", action="store_true", help="start in mode 'flying'")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    cf = ConfigFile.load(Path(args.config))
    ws = Workspace.from_section(cf.section("workspace"))
    cfg = UiConfig.from_section(cf.section("ui", required=False))
    if args.port is not None:
        cfg = UiConfig(**{**cfg.__dict__, "port": args.port})
    feeder = DemoFeeder(ws)
    if args.start_flying:
        feeder.mode, feeder.pilot = "flying", "joystick"
    commands = CommandQueue()
    ui = OperatorUI(cfg, ws, commands)
    url = ui.start()
    print(f"operator page: {url}", flush=True)
    stop = False

    def _sig(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _sig)
    signal.signal(signal.SIGINT, _sig)
    dt = 1.0 / args.rate
    t0 = time.perf_counter()
    next_t = t0
    last_log = t0
    try:
        while not stop:
            now = time.perf_counter()
            t = now - t0
            if args.seconds and t > args.seconds:
                break
            for cmd in commands.drain():
                feeder.handle(cmd)
            ui.publish(feeder.step(t, dt))
            if now - last_log > 10.0:
                s = ui.stats()
                log.info("render %.1f Hz, tick %.2f ms (max %.1f), images %.1f ms, %d client(s)",
                         s.rate_hz, s.mean_tick_ms, s.max_tick_ms, s.mean_image_ms, s.clients)
                last_log = now
            next_t += dt
            time.sleep(max(next_t - time.perf_counter(), 0.0))
    finally:
        ui.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
