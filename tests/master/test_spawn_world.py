"""The master never reads the world (docs/world.md): a spawned slave gets ``world.file``
(and ``[sensor]``) as it gets every other ``--set`` override, and no module of the
master imports the world: neither its file reader and obstacles (``common.world.world``)
nor their geometry (``common.world.geometry``). The master may use what comes back down
the link, the scans' type (``common.world.sensor.Scan``), and the map it builds from
them (``common.world.occupancy``)."""

from __future__ import annotations

from master.cli import configure, parse_args
from master.spawn import SlaveProcess
from tests.support.import_scan import imports_of, tree_modules, within


def test_a_spawned_slave_gets_the_world_file_the_master_never_opens() -> None:
    sets = ['world.file="no/such/world.toml"', 'sensor.preset="multiranger"']
    setup = configure(parse_args(["--headless", *(a for s in sets for a in ("--set", s))]))
    assert all(s in setup.overrides for s in sets)  # checked by name only: the slave's keys
    cmd = SlaveProcess("configs/default.toml", "udp", overrides=list(setup.overrides)).cmd
    for s in sets:
        i = cmd.index(s)
        assert cmd[i - 1] == "--set"


WORLD_MODULES = ("common.world.world", "common.world.geometry", "common.world.map_truth")
"""What only the slave (and the tests' truth) may know: the world, its primitives, the
map compared with them."""


def test_no_module_of_the_master_imports_the_world() -> None:
    found = [f"{m} imports {i.module}"
             for m, (path, pkg) in tree_modules(("master",)).items()
             for i in imports_of(m, path.read_text(), pkg)
             if any(within(i.module, w) for w in WORLD_MODULES)
             or i.module in ("common.world", "common.world.sensor.World")]
    assert not found, found
    uses = {i.module for m, (path, pkg) in tree_modules(("master",)).items()
            for i in imports_of(m, path.read_text(), pkg) if within(i.module, "common.world")}
    assert uses <= {"common.world.sensor", "common.world.sensor.Scan",
                    "common.world.occupancy", "common.world.occupancy.OccupancyConfig",
                    "common.world.occupancy.OccupancyMap"}, uses
