"""Aggressive beginners in rooms the master does not know (issue 20, docs/world.md).

The envelope flights' harness (:mod:`tests.support.envelope_flights`: SDL's virtual
joystick in a real ``python -m master --pilot joystick --spawn-slave --headless``, the
seeded beginner slamming all four sticks for ``QUADTELE_ENVELOPE_FLY_S`` = 60 s), with the
slave given a world (``--set world.file=…``, which the master passes on and never reads),
its range sensor (``scan2d``: a 360° scanner with rangers up and down) and its avoidance
on. Each flight must keep every envelope check of the empty room and also touch nothing
(0 collisions, motors never cut) and keep at least half the safety distance
(``[world] safety_distance_m``) from every obstacle.

``make avoidance-flights`` flies all eight (marked ``sweep``: ``make test`` deselects them):
``pillars`` and ``warehouse`` × UDP and Zenoh × a clean link and ``delay 250ms 50ms`` (the
relay for UDP, the TCP proxy for Zenoh), two at a time, plus the control: the same
pilot in ``pillars`` without avoidance, which must collide (so the checks can fail).
``make test`` flies two of them, as the envelope test's delayed pair
(tests/system/test_envelope_flights.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.support.envelope_flights import (
    Flight,
    check_obstacles,
    fly,
    limits,
    record_figures,
    world_sets,
)

pytestmark = pytest.mark.slow

WORLDS = ("pillars", "warehouse")


@pytest.mark.sweep
@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("delayed", [False, True], ids=["clean", "delay250ms"])
def test_a_beginner_in_an_unknown_room_touches_nothing_on_udp_and_zenoh(
        tmp_path: Path, world: str, delayed: bool) -> None:
    base = 40 + (10 if delayed else 0) + (5 if world == "warehouse" else 0)
    kind = "delay" if delayed else "clean"
    flights = [Flight(f"{t}-{world}-{kind}", t, delayed, base + i, tmp_path,
                      sets=world_sets(world)) for i, t in enumerate(("udp", "zenoh"))]
    fly(tmp_path, flights)
    for f in flights:
        fig = json.loads((f.dir / "figures.json").read_text())
        check_obstacles(fig, f"{f.name}: {json.dumps(fig, default=str)}")


@pytest.mark.sweep
def test_without_avoidance_the_same_beginner_collides(tmp_path: Path) -> None:
    """The control: avoidance off, a collision does not cut the motors (the flight goes
    on, each contact counted), the same seed as the clean UDP flight in pillars."""
    f = Flight("udp-pillars-no-avoidance", "udp", False, 40, tmp_path,
               sets=(*world_sets("pillars", avoidance=False), 'world.on_collision="continue"'))
    f.start().wait()
    env, ws = limits()
    fig = record_figures(f, env, ws)
    print(json.dumps(fig, default=str))
    assert f.rc == 0
    assert fig["slave_collisions"] >= 1, fig
