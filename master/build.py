"""Build the master's pure objects from the config file (one place for the wiring)."""

from __future__ import annotations

import numpy as np

from common.config import ConfigError, ConfigFile
from common.control.bilateral import BilateralConfig, BilateralCoupling
from common.control.envelope import Envelope
from common.control.envelope_governor import GovernorConfig
from common.control.obstacle_avoidance import ObstacleAvoidance, ObstacleAvoidanceConfig
from common.control.virtual_pid import VirtualPID, VirtualPIDGains
from common.control.workspace import Workspace
from common.models.params import QuadParams
from common.sim.loops import VirtualSimConfig
from master.pilots.pilot import PILOTS, Pilot, PilotConfig
from master.virtual_drone import VirtualDrone


def build_pid(cf: ConfigFile) -> VirtualPID:
    p = QuadParams.from_section(cf.section("vehicle"))
    gains = VirtualPIDGains.from_section(cf.section("virtual", required=False))
    return VirtualPID(gains, p.mass_kg, p.g, thrust_max_N=4 * p.rotors.f_max_N)


def build_envelope(cf: ConfigFile) -> tuple[Envelope, GovernorConfig]:
    """``[envelope]`` (every key optional): the real vehicle's envelope and the virtual
    drone's governor tuning."""
    p = QuadParams.from_section(cf.section("vehicle"))
    sec = cf.section("envelope", required=False)
    return Envelope.from_section(p, sec), GovernorConfig.from_section(sec)


def build_drone(cf: ConfigFile) -> VirtualDrone:
    """The virtual drone of ``[vehicle]``, ``[virtual]``, ``[workspace]`` flying inside
    the ``[envelope]`` (the envelope governor between the sticks and the PID)."""
    p = QuadParams.from_section(cf.section("vehicle"))
    sec = cf.section("virtual", required=False)
    ws = Workspace.from_section(cf.section("workspace"))
    vsim = VirtualSimConfig.from_section(sec)
    start = np.array(vsim.initial_position_m)
    if not ws.room.contains(start):
        raise sec.fail("initial_position_m", f"must be inside the workspace box, got "
                                             f"{start.tolist()}")
    yaw = vsim.initial_yaw_rad
    envelope, gcfg = build_envelope(cf)
    avoidance = build_avoidance(cf, ws, p)
    try:
        return VirtualDrone(p, build_pid(cf), ws, np.array(start), yaw, envelope=envelope,
                            governor_config=gcfg, avoidance=avoidance)
    except ValueError as exc:  # the pieces do not fit (margin too large, ...)
        raise ConfigError(f"config sections [envelope]/[virtual]/[workspace]: {exc} "
                          f"({cf.path})") from None


def build_avoidance(cf: ConfigFile, ws: Workspace, p: QuadParams) -> ObstacleAvoidance | None:
    """``[master_avoidance]`` (docs/world.md, Master-side avoidance): the virtual drone's
    braking for the obstacles the master knows; None when ``enabled = "off"``. With
    ``"auto"`` (the default) it brakes for the ``[workspace]`` obstacles and, once the
    map's occupied points are plugged in (:meth:`ObstacleAvoidance.set_source`), for
    those; with nothing known it does nothing (the sticks pass as the same floats)."""
    cfg = ObstacleAvoidanceConfig.from_section(cf.section("master_avoidance", required=False))
    if cfg.enabled == "off":
        return None
    return ObstacleAvoidance(cfg, p.radius_m, ws)


def build_pilot(cf: ConfigFile, name: str, pid: VirtualPID) -> Pilot:
    pcfg = PilotConfig.from_section(cf.section("pilot", required=False))
    if name == "joystick":
        from master.pilots.joystick import JoystickConfig, JoystickPilot

        jcfg = JoystickConfig.from_section(cf.section("joystick", required=False))
        return JoystickPilot(pcfg, pid, jcfg)
    if name not in PILOTS:
        raise ValueError(f"unknown pilot {name!r}; choose one of joystick, "
                         f"{', '.join(PILOTS)}")
    return PILOTS[name](pcfg, pid)


def build_coupling(cf: ConfigFile, drone: VirtualDrone) -> BilateralCoupling | None:
    """``[bilateral]`` (design §11): the coupling of the virtual drone to the phantom, or
    None when it is off (the default: the thesis's unilateral scheme)."""
    cfg = BilateralConfig.from_section(cf.section("bilateral", required=False))
    return BilateralCoupling(cfg, drone.pid) if cfg.enabled else None
