"""An unexpected collision fails a flight (docs/world.md), as an unexpected failsafe does.

Every flight harness that reads a slave's summary passes it here; a flight that means to
collide says so (``collisions_expected``). A summary without the ``collisions`` key
fails too: a slave that does not report its collisions cannot pass as one that had
none. The Betaflight backend flies its own physics, without the world (None)."""

from __future__ import annotations

import json
from typing import Any


def assert_no_collision(slave: dict[str, Any] | None, where: str = "") -> None:
    """The slave summary ``slave`` counts no collision (the log names them if it does)."""
    assert slave is not None, f"no slave summary {where}"
    assert "collisions" in slave, f"the slave summary has no collisions count {where}"
    if slave.get("vehicle_backend") == "betaflight-sitl" and slave["collisions"] is None:
        return
    log = (slave.get("world") or {}).get("collision_log")
    assert slave["collisions"] == 0, (f"{slave['collisions']} collision(s): "
                                      f"{json.dumps(log)} {where}")
