"""Collisions are real in the emulator (slave/collision.py, docs/world.md).

In-process :class:`slave.site.SlaveSite` with a fake link and simulated time: a master
flies the drone into a pillar of the pillars world, its sensor and avoidance off (a world
turns both on by default: tests/slave/test_avoidance.py). The motors are cut, the
drone falls to the floor and ends landed and disarmed, and the summary counts the
collision; with ``on_collision = "continue"`` it slides along the pillar and never
enters it. The distances and the time within the safety distance are those of the
geometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.control.quaternion_feedback import QuaternionGains
from common.models.params import QuadParams
from common.models.state import make_state
from common.sim.emulated_drone import EmulatedDrone
from common.world.world import World
from slave.collision import Contacts, resolve_contact
from slave.site import SlaveSite, load_parts
from tests.slave.test_own_box import HostileSim
from tests.support.fake_slave_link import FakeLink
from tests.support.slave_process import ROOT

DEFAULT = ROOT / "configs" / "default.toml"
BLIND = ('sensor.preset="off"', 'avoidance.enabled="off"')
"""No sensor and no avoidance: a world file turns both on by default (slave/world.py),
and these flights must reach the pillar."""
PILLAR = np.array([2.0, 0.0])  # obstacle 1 of configs/worlds/pillars.toml, radius 0.15 m
R_PILLAR, R_DRONE = 0.15, 0.26


class WorldSim(HostileSim):
    """The hostile master's site (tests/slave/test_own_box.py) in the pillars world,
    tracking ``target``/``speed`` (R) and recording the drone's positions."""

    def __init__(self, *sets: str) -> None:
        super().__init__('world.file="worlds/pillars.toml"', *sets)
        self.goal = np.array([0.0, 0.0, 1.0])
        self.speed = np.zeros(3)
        self.target = lambda _t: (self.goal, self.speed)
        self.positions: list[np.ndarray] = []

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 100)):
            super().run(0.01)
            self.positions.append(self.site.vehicle.state[:3].copy())

    def fly_through_the_pillar(self, y: float = 0.0) -> None:
        """Along ``y`` at 1 m/s from x = 0 to x = 3.4 (the pillar stands at x = 2, y = 0)."""
        self.fly()
        for k in range(1, 351):
            self.goal = np.array([min(0.01 * k, 3.4), y, 1.0])
            self.speed = np.array([1.0 if k < 340 else 0.0, 0.0, 0.0])
            self.run(0.01)
        self.speed = np.zeros(3)


def test_flying_into_a_pillar_cuts_the_motors_and_the_drone_falls_and_disarms() -> None:
    sim = WorldSim(*BLIND)
    sim.fly_through_the_pillar()
    sim.run(3.0)
    s = sim.site.summary()
    assert s["collisions"] == 1, s["world"]
    assert s["world"]["collision_log"][0]["with"].startswith("obstacle 1 (cylinder")
    assert s["final_mode"] == "landed" and s["armed"] is False
    assert any(t["cause"] == "collision" and t["to"] == "landing" for t in s["transitions"])
    p = np.array(sim.positions)
    hit = int(np.argmax(np.linalg.norm(p[:, :2] - PILLAR, axis=1) < R_PILLAR + R_DRONE + 1e-3))
    assert p[hit:, 0].max() < PILLAR[0] - R_PILLAR  # it never got past the pillar
    assert p[-1, 2] == pytest.approx(0.0) and s["final_position_r"][2] == 0.0  # on the floor
    assert s["min_obstacle_distance_m"] < 0.0 < s["time_within_safety_s"]
    assert s["failsafe_events"] == {}  # a collision is no link failsafe, but it is counted


def test_with_continue_the_drone_slides_along_the_pillar_and_never_enters_it() -> None:
    sim = WorldSim(*BLIND, 'world.on_collision="continue"')
    sim.fly_through_the_pillar(y=0.1)  # off the axis: the contact has a tangent
    sim.run(3.0)
    s = sim.site.summary()
    assert s["collisions"] >= 1 and s["final_mode"] == "flying"
    p = np.array(sim.positions)
    gap = np.linalg.norm(p[:, :2] - PILLAR, axis=1) - R_PILLAR - R_DRONE
    assert gap.min() > -0.01  # resolved each step: at most one step's travel inside
    assert p[-1, 0] > PILLAR[0] + R_PILLAR  # around it, to the far side
    assert s["min_obstacle_distance_m"] == pytest.approx(gap.min(), abs=2e-3)


@pytest.mark.parametrize(("x", "within"), [(-0.95, False), (-1.3, True)])
def test_the_summary_times_the_flight_within_the_safety_distance(x: float, within: bool) -> None:
    sim = WorldSim(*BLIND)
    sim.fly()
    sim.goal = np.array([x, 0.0, 1.0])
    sim.run(6.0)  # the pillar at (-2, 0): 0.59 m and 0.29 m from the drone's surface
    sim.site.contacts.time_within_safety_s = 0.0
    sim.run(2.0)
    s = sim.site.summary()
    assert s["collisions"] == 0
    assert s["min_obstacle_distance_m"] == pytest.approx(2.0 + x - R_PILLAR - R_DRONE, abs=0.05)
    assert s["time_within_safety_s"] == (pytest.approx(2.0, abs=0.01) if within else 0.0)


def _drone() -> EmulatedDrone:
    cf = ConfigFile.load(DEFAULT)
    return EmulatedDrone(QuadParams.from_section(cf.section("vehicle")),
                         QuaternionGains.from_section(cf.section("controller.slave")))


def test_a_wall_or_the_ceiling_is_a_collision_too() -> None:
    d = _drone()
    c = Contacts(World.empty([-4, -4, 0], [4, 4, 3]), R_DRONE)
    x = make_state((3.8, 0.0, 1.0))
    x[3] = 2.0  # toward the wall at x = 4
    d.reset(x)
    assert c.after_step(d, 0.002)
    assert c.collisions == 1 and c.crashed and not d.motors_on
    assert d.state[0] == pytest.approx(4.0 - R_DRONE) and d.state[3] == 0.0
    assert c.events[0]["with"] == "wall"
    assert not c.after_step(d, 0.002) and c.collisions == 1  # still touching: one event
    c2 = Contacts(World.empty([-4, -4, 0], [4, 4, 3]), R_DRONE, cut_motors=False)
    d2 = _drone()
    d2.reset(make_state((0.0, 0.0, 2.9)))
    assert c2.after_step(d2, 0.002) and d2.motors_on  # the ceiling; continue: motors on
    assert d2.state[2] == pytest.approx(3.0 - R_DRONE)


def test_a_contact_keeps_the_sliding_velocity_and_removes_the_one_into_the_surface() -> None:
    x = make_state((1.0, 0.0, 1.0))
    x[3:6] = (-2.0, 1.0, 0.5)
    out = resolve_contact(x, np.array([1.0, 0.0, 0.0]), 0.05)
    assert out[0] == pytest.approx(1.05) and list(out[3:6]) == [0.0, 1.0, 0.5]
    x[3] = 2.0  # leaving the surface: untouched
    assert resolve_contact(x, np.array([1.0, 0.0, 0.0]), 0.05)[3] == 2.0


def test_a_box_margin_that_lets_the_airframe_touch_the_wall_is_refused() -> None:
    cf = ConfigFile.load(DEFAULT).with_overrides(["envelope.box_margin_m=0.2"])
    with pytest.raises(ConfigError, match=r"envelope.box_margin_m must be > \[vehicle\] "
                                          r"radius_m \(0.26 m\)"):
        load_parts(cf)


def test_the_empty_default_world_is_the_box_and_counts_nothing() -> None:
    params, gains, cfg = load_parts(ConfigFile.load(DEFAULT))
    site = SlaveSite(cfg, params, gains, FakeLink())
    s = site.summary()
    assert s["collisions"] == 0 and s["world"]["name"] == "empty" and s["sensor"] is None
    assert s["min_obstacle_distance_m"] is None and math.isclose(s["time_within_safety_s"], 0)


def test_a_flight_that_collided_fails_the_flight_harnesses() -> None:
    """(robustness.Flight calls it unless the flight declares collisions_expected.)"""
    from tests.support.collisions import assert_no_collision

    sl = {"collisions": 1, "world": {"collision_log": [{"with": "obstacle 1 (cylinder)"}]}}
    with pytest.raises(AssertionError, match=r"1 collision\(s\): .*obstacle 1"):
        assert_no_collision(sl)
    with pytest.raises(AssertionError, match="no collisions count"):
        assert_no_collision({"failsafe_events": {}})  # a slave that does not report them
    assert_no_collision({"collisions": 0})
    assert_no_collision({"collisions": None, "vehicle_backend": "betaflight-sitl"})
    with pytest.raises(AssertionError):
        assert_no_collision({"collisions": None, "vehicle_backend": "emulated"})
