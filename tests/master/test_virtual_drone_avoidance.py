"""The master's avoidance in the virtual drone (docs/world.md, Master-side avoidance): an
aggressive seeded beginner (common/sim/beginner.py) flying the virtual drone alone among
the cells of the shipped worlds' surfaces never gets within half the safety distance;
without the avoidance the same pilot flies into the obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigFile
from common.maths.frames import vector_v_to_r
from common.sim.beginner import BeginnerPilot
from common.world.world import World
from master.build import build_drone
from tests.support.world_points import ROOM_HI_R, ROOM_LO_R, world_cells

CF = ConfigFile.load("configs/default.toml")
DT = 1e-3
SAFETY_M = 0.5


def fly_beginner(world: str, seed: int, duration_s: float, avoid: bool) -> float:
    """The smallest surface-to-surface distance to the world's obstacles (the truth)."""
    pts = world_cells(world)
    truth = World.load(f"configs/worlds/{world}.toml", ROOM_LO_R, ROOM_HI_R)
    d = build_drone(CF if avoid else CF.with_overrides(['master_avoidance.enabled="off"']))
    if d.avoidance is not None:
        d.avoidance.set_source(lambda: pts)
    d.reset((0.0, 1.2, 0.0))
    d.armed = True
    pilot = BeginnerPilot(seed=seed, duration_s=duration_s)
    dmin = math.inf
    s = pilot.sticks_at(0.0)
    for i in range(round(duration_s / DT)):
        if i % 10 == 0:  # the pilot at the link rate, the drone at 1 kHz
            s = pilot.sticks_at(i * DT)
        d.step(s, DT)
        if i % 10 == 0:
            dmin = min(dmin, truth.distances(vector_v_to_r(d.position))[0] - 0.26)
    assert d.box_clamps == 0
    return dmin


def test_a_beginner_for_15_s_among_the_pillars_keeps_half_the_safety_distance() -> None:
    assert fly_beginner("pillars", 2, 15.0, avoid=True) >= 0.5 * SAFETY_M


def test_without_the_avoidance_the_same_beginner_hits_a_pillar() -> None:
    """The test above can fail."""
    assert fly_beginner("pillars", 2, 15.0, avoid=False) < 0.0


@pytest.mark.slow  # four 60 s flights
@pytest.mark.untimed  # simulated time: pure CPU
@pytest.mark.parametrize("world", ["pillars", "warehouse"])
def test_an_aggressive_beginner_for_60_s_never_gets_within_half_the_safety_distance(
        world: str) -> None:
    with_it = fly_beginner(world, 1, 60.0, avoid=True)
    without = fly_beginner(world, 1, 60.0, avoid=False)
    assert with_it >= 0.5 * SAFETY_M, f"{world}: {with_it:.3f} m"
    assert without < 0.0, f"{world}: the pilot never met an obstacle ({without:.3f} m)"
    assert np.isfinite(with_it)
