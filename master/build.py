"""Build the master's pure objects from the config file (one place for the wiring)."""

from __future__ import annotations

import math

import numpy as np

from common.config import ConfigFile
from common.control.virtual_pid import VirtualPID, VirtualPIDGains
from common.control.workspace import Workspace
from common.models.params import QuadParams
from master.pilots import PILOTS, Pilot, PilotConfig
from master.virtual_drone import VirtualDrone


def build_pid(cf: ConfigFile) -> VirtualPID:
    p = QuadParams.from_section(cf.section("vehicle"))
    gains = VirtualPIDGains.from_section(cf.section("virtual", required=False))
    return VirtualPID(gains, p.mass_kg, p.g, thrust_max_N=4 * p.rotors.f_max_N)


def build_drone(cf: ConfigFile) -> VirtualDrone:
    p = QuadParams.from_section(cf.section("vehicle"))
    sec = cf.section("virtual", required=False)
    ws = Workspace.from_section(cf.section("workspace"))
    start = sec.vector("initial_position_m", 3, [0.0, 0.0, 0.0])
    if not ws.room.contains(start):
        raise sec.fail("initial_position_m", f"must be inside the workspace box, got "
                                             f"{start.tolist()}")
    yaw = math.radians(sec.float("initial_yaw_deg", 0.0))
    return VirtualDrone(p, build_pid(cf), ws, np.array(start), yaw)


def build_pilot(cf: ConfigFile, name: str, pid: VirtualPID) -> Pilot:
    pcfg = PilotConfig.from_section(cf.section("pilot", required=False))
    if name == "joystick":
        from master.joystick import JoystickConfig, JoystickPilot

        jcfg = JoystickConfig.from_section(cf.section("joystick", required=False))
        return JoystickPilot(pcfg, pid, jcfg)
    if name not in PILOTS:
        raise ValueError(f"unknown pilot {name!r}; choose one of joystick, "
                         f"{', '.join(PILOTS)}")
    return PILOTS[name](pcfg, pid)
