"""The slave's world and sensor from its configuration: ``[world]`` and ``[sensor]``.

The slave alone knows its world (docs/world.md): ``python -m slave --world FILE`` (or
``[world] file``) loads the obstacles of a TOML file in R, checked against the room (the
``[workspace]`` box in R) and the take-off column above the start; ``[sensor]`` puts an
emulated range sensor on the drone (:mod:`common.world.sensor`), and ``[avoidance]`` the
slave's own collision prevention from it. :func:`world_parts` builds them;
:class:`slave.collision.Contacts` makes the obstacles solid.

The defaults, ``[sensor] preset = "auto"`` and ``[avoidance] enabled = "auto"``, follow
the world: with a ``[world] file`` the ``scan2d`` scanner and the avoidance are on (with
both off, a pilot slamming the sticks in the pillars world at 250 ms collided 4 s after
take-off; with the scanner, whose scans feed the master's map and its avoidance, not
once in 60 s), without one (the empty box) both stay off and no scan goes on the wire,
as before. An explicit "off" is kept with a world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.config import ConfigFile, Section, param, read_config
from common.config.paths import config_dir
from common.control.box_guard import box_v_to_r
from common.control.workspace import Workspace
from common.link.protocol import MAX_SCAN_RANGE_M
from common.models.params import QuadParams
from common.world.sensor import SensorConfig, SensorSpec
from common.world.world import World, resolve_world_path
from slave.avoidance import AvoidanceConfig
from slave.scan_congestion import ScanCongestionConfig

NO_ROOM_M = 1e6
"""Half the side of the room without a ``[workspace]``: no walls within reach."""

ON_COLLISION = ("cut", "continue")


@dataclass(frozen=True)
class WorldConfig:
    """``[world]``: the obstacles the slave's drone flies among, and what a collision does."""

    file: str = param("", doc='a world file (TOML, R frame, docs/world.md); "" = the '
                              '[workspace] box alone (relative: to the current directory, '
                              'else to the shipped configs/)')
    seed: int = param(-1, ge=-1, doc="the seed of the world file's [random] obstacles "
                                     "(-1: the file's own)")
    on_collision: str = param("cut", choices=ON_COLLISION,
                              doc='"cut": the motors stop and the drone falls; "continue": '
                                  'the contact is resolved and the flight goes on')
    safety_distance_m: float = param(0.5, gt=0, unit="m",
                                     doc="the summary's time within this distance of an "
                                         "obstacle (PX4's CP_DIST)")

    @classmethod
    def from_section(cls, sec: Section) -> WorldConfig:
        return read_config(cls, sec)


@dataclass(frozen=True)
class WorldParts:
    """What the slave flies in: the world, its ``[world]``, the sensor and the avoidance
    (``[avoidance]`` when enabled; None otherwise); ``auto_resolved``: what the "auto"
    defaults resolved to, for the slave's start-up log ("" when nothing was auto)."""

    world: World
    cfg: WorldConfig
    sensor: SensorSpec | None
    sensor_seed: int = 0
    avoidance: AvoidanceConfig | None = None
    scan_budget_bytes_per_s: float = 0.0
    scan_congestion: ScanCongestionConfig = field(default_factory=ScanCongestionConfig)
    auto_resolved: str = ""


def room_r(workspace: Workspace | None, ground_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The room in R: the ``[workspace]`` box mapped by (3.11), or a huge room on the
    floor without one."""
    if workspace is None:
        return (np.array([-NO_ROOM_M, -NO_ROOM_M, ground_z_m]),
                np.array([NO_ROOM_M, NO_ROOM_M, NO_ROOM_M]))
    return box_v_to_r(workspace.lo, workspace.hi)


def world_parts(cf: ConfigFile, params: QuadParams, workspace: Workspace | None,
                ground_z_m: float, climb_to_m: float,
                box_margin_m: float | None = None) -> WorldParts:
    """``[world]`` and ``[sensor]`` of ``cf``, the world file loaded and checked
    (:class:`common.world.world.WorldError` names the file and the entry). With the
    slave's own box (``box_margin_m``), the margin must exceed the airframe's radius:
    else the box itself would put the airframe against the wall."""
    if workspace is not None and box_margin_m is not None and box_margin_m <= params.radius_m:
        raise cf.section("envelope", required=False).fail(
            "box_margin_m", f"must be > [vehicle] radius_m ({params.radius_m:g} m): the "
                            f"slave's box would let the airframe touch the walls, got "
                            f"{box_margin_m:g}")
    sec = cf.section("world", required=False)
    wcfg = WorldConfig.from_section(sec)
    lo, hi = room_r(workspace, ground_z_m)
    if wcfg.file:
        path = resolve_world_path(wcfg.file, config_dir())
        world = World.load(path, lo, hi, start=(0.0, 0.0, ground_z_m), climb_to_m=climb_to_m,
                           radius_m=params.radius_m,
                           seed=None if wcfg.seed < 0 else wcfg.seed)
    else:
        world = World.empty(lo, hi)
    ssec = cf.section("sensor", required=False)
    given = SensorConfig.from_section(ssec)
    scfg = given.resolved(world_file=bool(wcfg.file))
    try:
        spec = scfg.spec()
    except ValueError as exc:
        raise ssec.fail("range_min_m", str(exc).partition(": ")[2]) from None
    asec = cf.section("avoidance", required=False)
    asked = AvoidanceConfig.from_section(asec)
    acfg = asked.resolved(sensor=spec is not None)
    if acfg.enabled == "on" and spec is None:
        raise asec.fail("enabled", 'needs a range sensor: set [sensor] preset (e.g. "scan2d")')
    if spec is not None and scfg.budget_bytes_per_s > 0 and spec.range_max_m > MAX_SCAN_RANGE_M:
        raise ssec.fail("range_max_m", f"must be <= {MAX_SCAN_RANGE_M:g} m for the scans on the "
                                       f"wire (or budget_bytes_per_s = 0), got "
                                       f"{spec.range_max_m:g}")
    said = [f"{what} auto -> {value}" for what, was, value in (
        ("[sensor] preset", given.preset, scfg.preset),
        ("[avoidance]", asked.enabled, acfg.enabled)) if was == "auto"]
    where = f"world {wcfg.file}" if wcfg.file else "no world file"
    return WorldParts(world, wcfg, spec, scfg.seed, acfg if acfg.enabled == "on" else None,
                      scfg.budget_bytes_per_s, ScanCongestionConfig.from_section(ssec),
                      f"{where}: {', '.join(said)}" if said else "")
