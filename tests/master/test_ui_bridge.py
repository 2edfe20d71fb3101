"""The master ↔ page contract: snapshots built from the session, page commands applied."""

from __future__ import annotations

import numpy as np

from common.config import ConfigFile
from master.session import MasterSession
from master.ui import Command, UiSnapshot
from master.ui_bridge import UiBridge

CF = ConfigFile.load("configs/default.toml")


class Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


def test_bridge_publishes_snapshots_and_applies_commands(tmp_path) -> None:
    clock = Clock()
    cf = ConfigFile.from_dict({**CF.data, "master": {**CF.data["master"],
                                                     "log_dir": str(tmp_path)}}, CF.path)
    s = MasterSession(cf, pilot="hover", link=None, clock=clock)
    b = UiBridge(cf, s)   # not started: publish() only stores the newest snapshot
    b.queue(Command("arm"))
    b.queue(Command("takeoff"))
    b.drain()
    for k in range(300):
        clock.t = k * 0.01
        s.tick()
    b.publish()
    snap = b.last
    assert isinstance(snap, UiSnapshot)
    assert snap.pilot == "hover" and snap.virtual_position[1] > 1.0
    assert snap.phantom_position is None and snap.link.state == "waiting"
    b.queue(Command("goto", target_xz=(1.0, -1.0), altitude_m=1.2))
    b.drain()
    assert s.pilot.name == "click"
    for k in range(300, 900):
        clock.t = k * 0.01
        s.tick()
    assert np.allclose(s.drone.position, [1.0, 1.2, -1.0], atol=0.05)
    b.publish()
    snap = b.last
    assert np.allclose(snap.target, [1.0, 1.2, -1.0])
    b.queue(Command("record", on=True))
    b.drain()
    assert s.recorder is not None
    s.tick()
    b.queue(Command("record", on=False))
    b.drain()
    assert s.recorder is None and list(tmp_path.glob("flight-*.mcap"))
