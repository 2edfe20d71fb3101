"""A lockstep flight of the real master session and the real slave site in one process,
over an in-memory link with a netem-like delay, for the bilateral coupling (design §11).

Everything runs on one simulated clock, so a flight is deterministic for a seed and
takes CPU time only (no sockets, no sleeping, no scheduler): the :class:`MasterSession`
ticks at the link rate (100 Hz) and the :class:`SlaveSite` at its control rate (500 Hz);
each datagram is delivered ``delay ± jitter`` (uniform, as netem without a distribution
table) after it was sent; with jitter they may arrive out of order, as on the relay.

The flight is the one of ``tests/system/test_envelope_flights.py``: the hover pilot arms
and takes off, and once the slave reports *flying* (plus 1 s) the seeded beginner of
:mod:`common.sim.beginner` slams all four sticks for ``fly_s``; then the hover pilot
takes the sticks back and lands. The figures are measured over the beginner's window.

    python -m tests.support.lockstep_sites [--fly-s 60] [--seed 11]   # the four flights
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import ConfigFile
from common.control.virtual_pid import Sticks
from common.link import LinkEndpoint, MessageType, Mode
from common.maths.quaternion import Array
from common.sim.beginner import BeginnerPilot
from master.build import build_pilot
from master.pilots.pilot import Pilot, PilotContext
from master.session import MasterSession
from slave.force_mode import build_ground_force
from slave.site import SlaveSite, load_parts
from tests.support.collisions import assert_no_collision
from tests.support.processes import CONFIG


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def ns(self) -> int:
        return round(self.t * 1e9)


class DelayedDirection:
    """One direction of the link: datagrams delivered ``delay ± jitter`` later."""

    def __init__(self, clock: Clock, delay_s: float, jitter_s: float,
                 rng: np.random.Generator) -> None:
        self.clock, self.delay_s, self.jitter_s, self.rng = clock, delay_s, jitter_s, rng
        self._q: list[tuple[float, int, bytes]] = []
        self._n = 0

    def put(self, data: bytes) -> None:
        d = self.delay_s + (self.rng.uniform(-self.jitter_s, self.jitter_s)
                            if self.jitter_s > 0 else 0.0)
        self._n += 1
        heapq.heappush(self._q, (self.clock.t + max(0.0, d), self._n, data))

    def take(self, max_items: int) -> list[bytes]:
        out = []
        while self._q and self._q[0][0] <= self.clock.t + 1e-12 and len(out) < max_items:
            out.append(heapq.heappop(self._q)[2])
        return out

    def ready(self) -> bool:
        return bool(self._q) and self._q[0][0] <= self.clock.t + 1e-12


class PipeEnd:
    """A transport (send/poll/wait/counters/close) on two delayed directions."""

    def __init__(self, out: DelayedDirection, inbox: DelayedDirection) -> None:
        self.out, self.inbox = out, inbox

    def send(self, data: bytes) -> bool:
        self.out.put(data)
        return True

    def poll(self, max_items: int = 256) -> list[bytes]:
        return self.inbox.take(max_items)

    def wait(self, timeout_s: float) -> bool:
        return self.inbox.ready()

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass


class BeginnerSticks(Pilot):
    """The seeded beginner on all four sticks, from ``t0_s`` of the session's time."""

    name = "joystick"

    def __init__(self, base: Pilot, beginner: BeginnerPilot, t0_s: float) -> None:
        super().__init__(base.cfg, base.autopilot.pid)
        self.beginner, self.t0_s = beginner, t0_s
        self.phase = "manual"

    def manual(self, ctx: PilotContext) -> Sticks | None:
        return self.beginner.sticks_at(ctx.t_s - self.t0_s)


def lockstep_sites(cf: ConfigFile, clock: Clock, delay_s: float, jitter_s: float,
                   rng: np.random.Generator, pilot: str) -> tuple[MasterSession, SlaveSite]:
    """The real master session and slave site on ``clock``, linked by two delayed
    directions; the slave built as its process builds it (ground-force handler included:
    inert while the references say onboard)."""
    up = DelayedDirection(clock, delay_s, jitter_s, rng)
    down = DelayedDirection(clock, delay_s, jitter_s, rng)
    m_link = LinkEndpoint(PipeEnd(up, down), sender_id="master",
                          sends=MessageType.REFERENCE, clock=clock.ns)
    s_link = LinkEndpoint(PipeEnd(down, up), sender_id="slave",
                          sends=MessageType.STATE, clock=clock.ns)
    params, gains, scfg = load_parts(cf)
    site = SlaveSite(scfg, params, gains, s_link,
                     ground=build_ground_force(cf, params, gains.K_pt))
    return MasterSession(cf, pilot=pilot, link=m_link, clock=clock), site


@dataclass(frozen=True)
class FlightFigures:
    bilateral: bool
    delay: str
    seed: int
    fly_s: float
    rms_error_m: float
    max_error_m: float
    max_tilt_deg: float
    max_outside_box_m: float
    min_flying_altitude_m: float | None
    failsafe_events: int
    virtual_path_m: float
    coupled_fraction: float | None
    landed: bool

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def fly(*, bilateral: bool, delay_s: float = 0.0, jitter_s: float = 0.0, seed: int = 11,
        fly_s: float = 60.0, extra: list[str] | None = None,
        trace: list[tuple[float, ...]] | None = None) -> FlightFigures:
    """One lockstep flight; the figures over the beginner's window."""
    sets = [f"bilateral.enabled={'true' if bilateral else 'false'}", *(extra or [])]
    cf = ConfigFile.load(CONFIG).with_overrides(sets)
    clock = Clock()
    rng = np.random.default_rng([seed, 7])
    session, site = lockstep_sites(cf, clock, delay_s, jitter_s, rng, "hover")
    hover = session.pilot
    slave_dt = 1.0 / site.cfg.rate_hz
    master_every = round(site.cfg.rate_hz / 100.0)
    t_flying: float | None = None
    t_start = t_end = None
    errs: list[float] = []
    max_tilt = 0.0
    min_alt = math.inf
    ticks = 0
    horizon = fly_s + 60.0
    while clock.t < horizon:
        site.tick(clock.t, clock.ns())
        if ticks % master_every == 0:
            session.tick()
            ph = session.phantom
            mode = None if ph is None else ph.report.mode
            if t_flying is None and mode is Mode.FLYING:
                t_flying = clock.t
            if t_start is None and t_flying is not None and clock.t >= t_flying + 1.0:
                t_start = clock.t
                session.pilot = BeginnerSticks(hover, BeginnerPilot(seed, fly_s),
                                               session.t_sim)
            if t_start is not None and t_end is None and clock.t >= t_start + fly_s:
                t_end = clock.t
                session.pilot = build_pilot(cf, "hover", session.drone.pid)
                session.operator("land")
            if t_start is not None and t_end is None and session.error is not None:
                errs.append(float(np.linalg.norm(session.error)))
                if trace is not None:
                    lam = 0.0 if session.coupling is None else session.coupling.lam
                    trace.append((clock.t - t_start, *session.error, *session.drone.velocity,
                                  lam))
            if t_end is not None and not session.drone.armed and mode in (
                    Mode.LANDED, Mode.IDLE):
                break
        x = site.vehicle.state
        if t_start is not None and t_end is None:
            max_tilt = max(max_tilt, _tilt_deg(x[6:10]))
            min_alt = min(min_alt, float(x[2]))
        ticks += 1
        clock.t = ticks * slave_dt
    s = site.summary()
    assert_no_collision(s, f"(lockstep {'bilateral' if bilateral else 'unilateral'}, "
                           f"seed {seed})")
    e = np.array(errs) if errs else np.zeros(1)
    cs = None if session.coupling is None else session.coupling.stats()["coupled_fraction"]
    return FlightFigures(
        bilateral, f"{delay_s * 1e3:.0f}ms {jitter_s * 1e3:.0f}ms", seed, fly_s,
        round(float(np.sqrt(np.mean(e * e))), 4), round(float(e.max()), 4),
        round(max(max_tilt, float(s.get("max_tilt_deg") or 0.0)), 2),
        round(float(s.get("max_outside_box_m") or 0.0), 4),
        None if not math.isfinite(min_alt) else round(min_alt, 3),
        int(sum((s.get("failsafe_events") or {}).values())),
        round(session.path_length_m, 2), cs,
        s.get("final_mode") in ("landed", "idle"))


def _tilt_deg(q_r: Array) -> float:
    """Angle between the body z axis and z_r (R frame, z up)."""
    q1, q2 = float(q_r[1]), float(q_r[2])
    c = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.support.lockstep_sites")
    ap.add_argument("--fly-s", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    for d, j in ((0.0, 0.0), (0.25, 0.05)):
        for on in (False, True):
            f = fly(bilateral=on, delay_s=d, jitter_s=j, seed=args.seed, fly_s=args.fly_s,
                    extra=args.set)
            print(json.dumps(f.as_dict()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
