"""Onboard reference lead (design §9): the virtual drone rolled forward over ĥ_up.

With onboard control the delay only shifts the reference: the slave tracks at time t
the virtual state sent at t − h_up, so the real drone lags the virtual one by the
up-link delay. Reference lead sends instead the state the virtual drone will have when
the reference arrives, predicted with the virtual drone's own model (2.60)–(2.62) and
PID (3.5)–(3.8) under the pilot's *current* sticks, held over the horizon:

    ξ_lead(t) = Φ_{ĥ_up}(x_v(t), sticks(t))  ≈  ξ_v(t + ĥ_up)

so the real drone at t + h_up tracks where the virtual drone is at that moment. The
prediction is exact while the sticks do not change over ĥ_up; a stick change shows
up h_up late, as without lead, but only its effect over ĥ_up is missed.

:func:`roll_forward` is duck-typed on a copy of the virtual drone (any object with
``x``, ``armed``, ``pid._int`` and ``step(sticks, dt)``), so it is pure with respect to
the drone being flown.

**Continuing the last rollout.** The flow of the virtual drone under constant sticks is
time-invariant: Φ_H(Φ_dt(x)) = Φ_dt(Φ_H(x)). So while the sticks have not changed, the
rollout of the next reference is the last one carried on by the time that passed (and
by the change of ĥ_up), a few steps instead of ĥ_up / dt of them
(:func:`continue_rollout`); the master starts a fresh one from the virtual drone when
the sticks change and every ``lead_reanchor_s`` at least, so what the two integrations
differ by never accumulates.
"""

from __future__ import annotations

import math
from typing import Any

from common.control.virtual_pid import Sticks


def roll_forward(shadow: Any, drone: Any, sticks: Sticks, horizon_s: float,
                 dt_s: float, max_steps: int | None = None) -> int:
    """Put ``shadow`` in ``drone``'s state and step it ``horizon_s`` ahead with ``sticks``.

    Steps of ``dt_s``, or of ``horizon_s / max_steps`` when that is longer: the cost of
    one rollout is bounded (each step is the virtual drone's, ~16 µs here, and one
    rollout runs per reference sent, at 100 Hz: 1 s at 2 ms steps was ~80 % of a core).
    At 8 ms steps a 1 s rollout lands within 1 cm of the 1 ms one (stick corners).

    Copies the 13-state, the arming, the PID's integrators (the whole state of
    (3.5)–(3.8)) and, with an envelope, the governor's state (its jerk-limited vertical
    demand, design §8); returns the number of steps taken (⌈horizon/dt⌉, the last one shorter).
    """
    shadow.x = list(drone.x)
    shadow.armed = drone.armed
    shadow.pid._int = list(drone.pid._int)
    gov, sgov = getattr(drone, "governor", None), getattr(shadow, "governor", None)
    if gov is not None and sgov is not None:
        sgov.z[:] = gov.z
    if horizon_s <= 0.0:
        return 0
    if max_steps is not None:
        dt_s = max(dt_s, horizon_s / max_steps)
    return continue_rollout(shadow, sticks, horizon_s, dt_s)


def continue_rollout(shadow: Any, sticks: Sticks, advance_s: float, dt_s: float) -> int:
    """Step ``shadow`` (the last rollout) ``advance_s`` further with ``sticks``, in steps of
    ``dt_s`` (the last shorter); the number of steps (module doc)."""
    if advance_s <= 0.0:
        return 0
    n = math.ceil(advance_s / dt_s - 1e-9)
    last = advance_s - (n - 1) * dt_s
    for i in range(n):
        shadow.step(sticks, dt_s if i < n - 1 else last)
    return n
