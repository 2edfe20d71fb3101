"""The slave keeps its own box and its envelope whatever the master sends (design §8).

In-process :class:`slave.site.SlaveSite` with a fake link and simulated time (as in
test_site.py): a hostile master sends references far outside the [workspace] box,
moving fast and jumping, or alternating between opposite corners. The emulated real
drone must stay within 0.1 m of the box, tilt at most the envelope's limit + 10°, and
never touch the floor while flying.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from common.config import ConfigFile
from common.control.box_guard import box_v_to_r
from common.link import Command, Mode, Reference
from common.maths.frames import vector_r_to_v
from common.maths.quaternion import IDENTITY
from slave.site import SlaveSite, load_parts
from tests.support.fake_slave_link import PERIOD_NS, FakeLink
from tests.support.slave_process import ROOT

Target = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""t (s) → (ξ, ξ̇) the master claims, in R."""


class HostileSim:
    """A slave site fed at 100 Hz by ``target(t)`` (R frame, mapped to V on the wire)."""

    def __init__(self, *sets: str) -> None:
        """``sets``: ``--set`` overrides of configs/default.toml."""
        cf = ConfigFile.load(ROOT / "configs" / "default.toml").with_overrides(list(sets))
        params, gains, cfg = load_parts(cf)
        self.cfg = cfg
        self.link = FakeLink()
        self.site = SlaveSite(cfg, params, gains, self.link)
        self.t_ns = 10**12
        self.counter = 0
        self.command = Command.NONE
        lo, hi = box_v_to_r(cfg.workspace.lo, cfg.workspace.hi)
        self.lo_r, self.hi_r = lo, hi
        centre = 0.5 * (lo + hi)
        self.target: Target = lambda t: (centre, np.zeros(3))

    def issue(self, cmd: Command) -> None:
        self.counter += 1
        self.command = cmd

    def run(self, seconds: float) -> None:
        for k in range(round(seconds * 500)):
            self.t_ns += PERIOD_NS
            if k % 5 == 0:
                xi_r, xi_dot_r = self.target(self.t_ns / 1e9)
                self.link.deliver(Reference(vector_r_to_v(xi_r), vector_r_to_v(xi_dot_r),
                                            IDENTITY, IDENTITY, self.command, self.counter),
                                  self.t_ns)
            self.site.tick(self.t_ns / 1e9, self.t_ns)

    def fly(self) -> None:
        """Arm, take off toward the box centre, until flying."""
        self.issue(Command.ARM)
        self.run(0.1)
        self.issue(Command.TAKEOFF)
        self.run(6.0)
        assert self.site.mode.mode is Mode.FLYING


def hostile_target(seed: int, lo: np.ndarray, hi: np.ndarray) -> Target:
    """References 20 m outside the box, moving at 10 m/s, jumping every 0.2–1.0 s."""
    rng = np.random.default_rng(seed)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    segments: list[tuple[float, np.ndarray, np.ndarray]] = []
    t = 0.0
    while t < 600.0:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        # a point 20 m beyond the box on each axis it leaves by, in a random direction
        base = centre + np.sign(direction) * (half + 20.0) * (np.abs(direction) > 0.3)
        velocity = rng.normal(size=3)
        velocity *= 10.0 / np.linalg.norm(velocity)
        segments.append((t, base, velocity))
        t += float(rng.uniform(0.2, 1.0))
    starts = np.array([s[0] for s in segments])
    t0: list[float] = []

    def target(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if not t0:
            t0.append(t_s)
        tr = t_s - t0[0]
        i = int(np.searchsorted(starts, tr, side="right")) - 1
        s0, base, velocity = segments[i]
        return base + velocity * (tr - s0), velocity

    return target


def corners_target(lo: np.ndarray, hi: np.ndarray, period_s: float = 0.3) -> Target:
    """Opposite corners of the box (floor and ceiling included), swapped every 0.3 s."""
    a, b = lo.copy(), hi.copy()
    t0: list[float] = []

    def target(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if not t0:
            t0.append(t_s)
        return (a if int((t_s - t0[0]) / period_s) % 2 == 0 else b), np.zeros(3)

    return target


def check_envelope(sim: HostileSim) -> dict[str, float]:
    s = sim.site.summary()
    tilt_limit = math.degrees(sim.cfg.envelope.tilt_max_rad)
    assert s["final_mode"] == "flying" and s["failsafe_events"] == {}
    assert s["max_outside_box_m"] <= 0.1, s
    assert s["max_tilt_deg"] <= tilt_limit + 10.0, s
    assert s["ground_contacts_flying"] == 0, s
    assert s["min_flying_altitude_m"] > sim.cfg.modes.touchdown_height_m, s
    return s


@pytest.mark.parametrize("seed", [1, 2])
def test_a_hostile_master_20_m_outside_at_10_m_s_cannot_push_the_drone_out(seed: int) -> None:
    sim = HostileSim()
    sim.fly()
    sim.target = hostile_target(seed, sim.lo_r, sim.hi_r)
    sim.run(40.0)
    s = check_envelope(sim)
    limits = s["time_at_limits_s"]
    assert limits["box"] > 30.0  # the references were outside nearly all the time
    assert limits["speed"] > 10.0 and limits["tilt"] > 1.0
    # the drone did fly to the walls: it was not just hovering in the middle
    x = sim.site.vehicle.state
    assert s["max_tilt_deg"] > 20.0 and np.all(np.isfinite(x))


def test_references_swapping_opposite_corners_every_0_3_s_stay_inside() -> None:
    sim = HostileSim()
    sim.fly()
    sim.target = corners_target(sim.lo_r, sim.hi_r)
    sim.run(20.0)
    s = check_envelope(sim)
    assert s["time_at_limits_s"]["box"] > 19.0  # the corners are outside the guarded box


def test_a_benign_reference_inside_the_box_meets_no_limit() -> None:
    sim = HostileSim()
    sim.fly()
    centre = 0.5 * (sim.lo_r + sim.hi_r)
    t0 = sim.t_ns / 1e9  # a slow swing from where the drone hovers
    sim.target = lambda t: (centre + np.array([0.5 * math.sin(t - t0), 0.0, 0.0]),
                            np.array([0.5 * math.cos(t - t0), 0.0, 0.0]))
    sim.site.vehicle.drone.reset_monitor()
    box0, speed0 = sim.site.time_box_s, sim.site.time_speed_s
    sim.run(10.0)
    s = sim.site.summary()
    assert s["time_at_limits_s"]["tilt"] == 0.0 and s["time_at_limits_s"]["thrust"] == 0.0
    assert s["time_at_limits_s"]["rate"] == 0.0
    assert sim.site.time_box_s == box0 and sim.site.time_speed_s == speed0
