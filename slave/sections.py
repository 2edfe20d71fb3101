"""The slave's config sections and their readers: the slave's registry (design §12).

:data:`SECTIONS` is what ``python -m slave`` checks before it opens a socket: the common
sections, ``[slave]`` (read by :class:`slave.site.SlaveConfig`), ``[betaflight]``,
``[world]`` and ``[sensor]`` (:mod:`slave.world`) and the master's section names (their
keys are the master's to check).
"""

from __future__ import annotations

from common.config.sections import SectionSpec, site_registry
from common.world.sensor import SensorConfig
from slave.avoidance import AvoidanceConfig
from slave.betaflight.config import BetaflightConfig
from slave.scan_congestion import ScanCongestionConfig
from slave.site import SlaveConfig
from slave.world import WorldConfig

SECTIONS = site_registry("slave", {
    "slave": SectionSpec("slave", (SlaveConfig,)),
    "betaflight": SectionSpec("slave", (BetaflightConfig,)),
    "world": SectionSpec("slave", (WorldConfig,)),
    "sensor": SectionSpec("slave", (SensorConfig, ScanCongestionConfig)),
    "avoidance": SectionSpec("slave", (AvoidanceConfig,)),
})
"""Section name → spec, for ``check_config(cf, SECTIONS)``."""


if __name__ == "__main__":
    from common.config.check import main

    raise SystemExit(main(sections=SECTIONS, prog="python -m slave.sections"))
