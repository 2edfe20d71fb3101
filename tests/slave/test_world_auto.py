"""``[sensor] preset = "auto"`` and ``[avoidance] enabled = "auto"``, the defaults
(slave/world.py, docs/world.md): a world file puts the ``scan2d`` scanner on the drone
and the slave's avoidance on; without one (the empty box) both stay off, as before. An
explicit "off" stays off with a world; an explicit avoidance "on" without a sensor is
refused. The slave says at its start what auto resolved to."""

from __future__ import annotations

import logging

import pytest

from common.config import ConfigError, ConfigFile
from slave.__main__ import _announce_world
from slave.site import SlaveSite, load_parts
from slave.world import WorldParts
from tests.slave.test_collision import DEFAULT
from tests.support.fake_slave_link import FakeLink

PILLARS = 'world.file="worlds/pillars.toml"'


def _parts(*sets: str) -> WorldParts:
    _, _, cfg = load_parts(ConfigFile.load(DEFAULT).with_overrides(list(sets)))
    assert cfg.world is not None
    return cfg.world


def test_the_shipped_defaults_are_auto() -> None:
    cf = ConfigFile.load(DEFAULT)
    assert cf.section("sensor").str("preset") == "auto"
    assert cf.section("avoidance").str("enabled") == "auto"


def test_a_world_file_gets_the_scanner_and_the_avoidance_by_default() -> None:
    w = _parts(PILLARS)
    assert w.sensor is not None and w.sensor.name == "scan2d"
    assert w.avoidance is not None and w.avoidance.enabled == "on"
    assert w.auto_resolved == ("world worlds/pillars.toml: [sensor] preset auto -> scan2d, "
                               "[avoidance] auto -> on")


def test_without_a_world_file_the_sensor_and_the_avoidance_stay_off() -> None:
    w = _parts()
    assert w.sensor is None and w.avoidance is None and not w.world.obstacles
    assert w.scan_budget_bytes_per_s > 0  # the budget is there, but no sensor: no scans
    assert w.auto_resolved == ("no world file: [sensor] preset auto -> off, "
                               "[avoidance] auto -> off")


@pytest.mark.parametrize(("sets", "sensor", "avoidance", "said"), [
    (('sensor.preset="off"',), None, False, "[avoidance] auto -> off"),
    (('avoidance.enabled="off"',), "scan2d", False, "[sensor] preset auto -> scan2d"),
    (('sensor.preset="off"', 'avoidance.enabled="off"'), None, False, ""),
    (('sensor.preset="multiranger"',), "multiranger", True, "[avoidance] auto -> on"),
])
def test_an_explicit_choice_with_a_world_is_kept(sets: tuple[str, ...], sensor: str | None,
                                                 avoidance: bool, said: str) -> None:
    w = _parts(PILLARS, *sets)
    assert (w.sensor.name if w.sensor is not None else None) == sensor
    assert (w.avoidance is not None) is avoidance
    assert w.auto_resolved == (f"world worlds/pillars.toml: {said}" if said else "")


@pytest.mark.parametrize("world", [(PILLARS,), ()])
def test_avoidance_on_without_a_sensor_is_still_refused(world: tuple[str, ...]) -> None:
    with pytest.raises(ConfigError, match=r"avoidance\.enabled needs a range sensor"):
        _parts(*world, 'sensor.preset="off"', 'avoidance.enabled="on"')


def test_a_bad_value_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"avoidance\.enabled"):
        _parts('avoidance.enabled="maybe"')


def test_the_slave_says_at_its_start_what_auto_resolved_to(
        caplog: pytest.LogCaptureFixture) -> None:
    params, gains, cfg = load_parts(ConfigFile.load(DEFAULT).with_overrides([PILLARS]))
    site = SlaveSite(cfg, params, gains, FakeLink())
    with caplog.at_level(logging.INFO, logger="slave"):
        _announce_world(site)
    said = [r.getMessage() for r in caplog.records if "auto ->" in r.getMessage()]
    assert said == ["slave: world worlds/pillars.toml: [sensor] preset auto -> scan2d, "
                    "[avoidance] auto -> on"], caplog.text
