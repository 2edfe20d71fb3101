"""The master's config sections and their readers: the master's registry (design §12).

:data:`SECTIONS` is what ``python -m master`` checks before it opens a socket: the
common sections, the master's own (below, with the classes that read them) and the
slave's section names (its keys are the slave's to check). ``[recorder]`` has no reader
of its own elsewhere: :class:`RecorderConfig` is here.

Nothing in ``master/`` imports this module but the entry point (it imports every reader).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, param, read_config
from common.config.impair import ImpairConfig
from common.config.sections import SectionSpec, site_registry
from common.control.bilateral import BilateralConfig
from common.control.obstacle_avoidance import ObstacleAvoidanceConfig
from common.control.virtual_pid import VirtualPIDGains
from common.sim.loops import VirtualSimConfig
from master.config import MasterConfig
from master.fleet import FleetConfig
from master.map import MapConfig
from master.pilots.joystick import JoystickConfig
from master.pilots.pilot import PilotConfig
from master.pilots.rumble import RumbleConfig
from master.ui.config import UiConfig


@dataclass(frozen=True)
class RecorderConfig:
    """``[recorder]``: the flight recorder (MCAP, JSON messages)."""

    rate_hz: float = param(100.0, gt=0, unit="Hz", doc="records per second of each channel")

    @classmethod
    def from_section(cls, sec: Section) -> RecorderConfig:
        return read_config(cls, sec)


def _impair_readers() -> tuple[type, ...]:
    """``[impair]``'s strings are parsed by the lab's impairment: imported only when the
    section is checked (the runtime imports the lab launcher only inside a function)."""
    from master.impair import LinkImpairment

    return (LinkImpairment,)


SECTIONS = site_registry("master", {
    "impair": SectionSpec("master", (ImpairConfig,), lazy=_impair_readers),
    "ui": SectionSpec("master", (UiConfig,)),
    "fleet": SectionSpec("master", (FleetConfig,)),
    "master": SectionSpec("master", (MasterConfig,)),
    "virtual": SectionSpec("master", (VirtualPIDGains, VirtualSimConfig)),
    "pilot": SectionSpec("master", (PilotConfig,)),
    "joystick": SectionSpec("master", (JoystickConfig, RumbleConfig)),
    "bilateral": SectionSpec("master", (BilateralConfig,)),
    "recorder": SectionSpec("master", (RecorderConfig,)),
    "map": SectionSpec("master", (MapConfig,)),
    "master_avoidance": SectionSpec("master", (ObstacleAvoidanceConfig,)),
})
"""Section name → spec, for ``check_config(cf, SECTIONS)``."""


if __name__ == "__main__":
    from common.config.check import main

    raise SystemExit(main(sections=SECTIONS, prog="python -m master.sections"))
