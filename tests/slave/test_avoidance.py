"""The slave's own collision prevention (slave/avoidance.py, docs/world.md).

In-process: the master's reference runs straight through a pillar of the pillars world.
With the 2D scanner and [avoidance] on, the drone stops at the safety distance and never
touches it; without, it collides (the same run as tests/slave/test_collision.py). The
limit cuts only the motion toward an obstacle: sliding along and backing away pass."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.models.state import make_state
from slave.avoidance import AvoidanceConfig, ObstacleBins, limit_reference
from slave.reference import RefR
from slave.site import load_parts
from tests.slave.test_collision import DEFAULT, PILLAR, R_DRONE, R_PILLAR, WorldSim

SCANNER_ON = ('sensor.preset="scan2d"', 'avoidance.enabled="on"')


def test_with_avoidance_the_drone_stops_at_the_safety_distance_before_the_pillar() -> None:
    sim = WorldSim(*SCANNER_ON)
    sim.fly_through_the_pillar()
    sim.run(4.0)
    s = sim.site.summary()
    p = np.array(sim.positions)
    gap = np.linalg.norm(p[:, :2] - PILLAR, axis=1) - R_PILLAR - R_DRONE
    print(f"\navoidance on: min gap {gap.min():.3f} m, final x {p[-1, 0]:.3f} m, "
          f"at the limit {s['avoidance']['time_at_limit_s']} s")
    assert s["collisions"] == 0 and s["final_mode"] == "flying"
    assert gap.min() > 0.25  # half the 0.5 m safety distance, at least
    assert abs(gap[-1] - 0.5) < 0.15  # parked near the safety distance
    assert s["avoidance"]["time_at_limit_s"] > 1.0 and s["avoidance"]["scans_used"] > 50


def test_without_avoidance_the_same_flight_collides() -> None:
    sim = WorldSim('sensor.preset="scan2d"')
    sim.fly_through_the_pillar()
    sim.run(1.0)
    assert sim.site.summary()["collisions"] == 1


def test_the_pilot_backs_away_and_slides_along_an_obstacle() -> None:
    cfg = AvoidanceConfig(enabled=True)
    bins = ObstacleBins(72, 0.5)
    x = make_state((0.0, 0.0, 1.0))
    d = np.full(72, np.inf)
    d[0] = R_DRONE + 0.5 + 0.1  # an obstacle 0.1 m beyond the safety distance, along +x
    ahead = RefR(np.array([1.0, 0.3, 1.0]), np.array([2.0, 0.5, 0.0]), np.array([1.0, 0, 0, 0]))
    out, changed = limit_reference(ahead, x, d, bins.u, cfg, R_DRONE)
    assert changed and out.xi[:2] @ bins.u[0] == pytest.approx(0.1)  # stops in front
    assert out.xi[1] == pytest.approx(0.3, abs=0.05)  # along it: kept (bar the 2.5° bin tilt)
    assert out.xi_dot[1] == pytest.approx(0.5, abs=0.1)
    assert out.xi_dot[:2] @ bins.u[0] <= np.sqrt(2 * 2.5 * 0.1) + 1e-9
    back = RefR(np.array([-1.0, 0.0, 1.0]), np.array([-2.0, 0.0, 0.0]), ahead.q_psi)
    assert limit_reference(back, x, d, bins.u, cfg, R_DRONE) == (back, False)
    free = np.full(72, np.inf)
    assert limit_reference(ahead, x, free, bins.u, cfg, R_DRONE) == (ahead, False)


def test_no_data_means_no_motion_unless_allowed() -> None:
    bins = ObstacleBins(72, 0.5)
    x = make_state((0.0, 0.0, 1.0))
    ref = RefR(np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))
    none = np.full(72, np.nan)
    out, _ = limit_reference(ref, x, none, bins.u, AvoidanceConfig(enabled=True), R_DRONE)
    assert np.allclose(out.xi[:2], 0.0, atol=1e-9) and np.allclose(out.xi_dot[:2], 0.0)
    go = AvoidanceConfig(enabled=True, go_no_data=True)
    assert limit_reference(ref, x, none, bins.u, go, R_DRONE) == (ref, False)


def test_avoidance_without_a_sensor_is_refused() -> None:
    cf = ConfigFile.load(DEFAULT).with_overrides(['avoidance.enabled="on"'])
    with pytest.raises(ConfigError, match=r"avoidance\.enabled needs a range sensor"):
        load_parts(cf)
