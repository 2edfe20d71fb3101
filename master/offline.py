"""Fly a pilot against the virtual drone in pure simulation (no link, no clock).

    from master.offline import fly
    log = fly(cf, "square", duration_s=40.0)
    log.positions  # (N, 3) in V

The same objects as the live master, stepped with simulated time: the pilot decides
at ``control_hz`` (the reference rate), the drone integrates at ``sim_rate_hz``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigFile
from common.maths.quaternion import Array
from master.build import build_drone, build_pilot
from master.pilots import Pilot, PilotContext, path_length
from master.virtual_drone import VirtualDrone


@dataclass(frozen=True)
class OfflineLog:
    t_s: Array
    states: Array        # (N, 13)
    sticks: Array        # (N, 4) roll, pitch, yaw, thrust
    desired_tilt: Array  # (N, 2) φ_d, θ_d
    requests: tuple[tuple[float, str], ...]

    @property
    def positions(self) -> Array:
        return self.states[:, 0:3]

    @property
    def path_length_m(self) -> float:
        return path_length(self.positions)


def fly(cf: ConfigFile, pilot: str | Pilot, duration_s: float, *,
        drone: VirtualDrone | None = None, control_hz: float = 100.0) -> OfflineLog:
    """Run ``pilot`` for ``duration_s`` of simulated time; the link is taken as up and the
    slave as armed."""
    drone = drone or build_drone(cf)
    p = build_pilot(cf, pilot, drone.pid) if isinstance(pilot, str) else pilot
    dt = 1.0 / drone_rate(cf)
    n_sub = max(1, round(1.0 / (control_hz * dt)))
    ts, xs, ss, tilts, reqs = [], [], [], [], []
    t = 0.0
    for _ in range(round(duration_s * control_hz)):
        ctx = PilotContext(t, drone.state, drone.armed, drone.on_ground)
        out = p.update(ctx)
        for r in out.requests:
            reqs.append((t, r))
            if r == "arm":
                drone.armed = True
            elif r == "disarm":
                drone.armed = False
        for _ in range(n_sub):
            drone.step(out.sticks, dt)
        t += n_sub * dt
        ts.append(t)
        xs.append(drone.state)
        ss.append(out.sticks.as_tuple())
        tilts.append((drone.phi_d, drone.theta_d))
    return OfflineLog(np.array(ts), np.array(xs), np.array(ss), np.array(tilts), tuple(reqs))


def drone_rate(cf: ConfigFile) -> float:
    return cf.section("virtual", required=False).float("sim_rate_hz", 1000.0, gt=0, le=10000)
