"""The slave site: link + mode machine + reference shaping + emulated drone, per tick.

One :class:`SlaveSite` object owns everything the remote site does in one control
period (:meth:`SlaveSite.tick`), in this order::

    link.poll()           every datagram validated by common.link; rejects counted; with
                          an HMAC key only messages confirmed for this session are used
      → mode machine      commands (once each), failsafe timings, take-off/landing ends
      → reference         per mode (flying: the master's, mapped V → R, or under ground
                          control the one that applies its F_u; hold, landing, take-off:
                          made here)
      → own box, then     in one place, once per tick (SlaveSite._keep_in_box): in every
                          airborne mode but landing, the reference is kept in the
                          [workspace] box minus the envelope's margins, braking for the
                          walls, within the speed limits (common.control.box_guard);
      → avoidance         then bounded by the obstacles its own sensor saw, braking to
                          stop at [avoidance] distance_m (slave.avoidance; when enabled)
      → vehicle           slave controller (3.13)–(3.16), bounded by the [envelope]
                          (common.control.bounded_force), motors, RK4, the world's
                          obstacles and walls (slave.collision), ground
      → sensor            the [sensor]'s beams due by now, cast at the new pose
      → link.send()       a StateReport every rate_hz/state_rate_hz ticks (100 Hz)
      → link.send_scan()  right after each state, within the scan budget, one chunk of
                          a completed scan (slave.scan_sender: scans after the state, v4)

:func:`run` drives it from a :class:`common.timing.FixedRateLoop` until asked to stop and
returns the summary. Time enters only as the tick time handed to :meth:`tick`.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from common.config import ConfigFile, Section, derived, nested, param, read_fields, same_as
from common.control.box_guard import GUARD_BOX, GUARD_SPEED, BoxGuard, box_v_to_r
from common.control.envelope import Envelope
from common.control.quaternion_feedback import QuaternionGains
from common.control.workspace import Workspace
from common.link import (
    CommandResult,
    LinkStats,
    Mode,
    Received,
    Reference,
    Rejected,
    StateReport,
)
from common.link.playout import PlayoutBuffer
from common.link.protocol import MAX_MS, Message, ScanChunk
from common.link.timeline import Played, ReferenceTimeline, TimelinePoint
from common.models.params import QuadParams
from common.models.state import OMEGA, POS, QUAT, VEL
from common.sim import kernels as kern
from common.sim.loops import VEHICLE_BACKENDS, SlaveSimConfig, check_not_a_vehicle_backend
from common.timing import FixedRateLoop, LoopStats
from common.world.sensor import RangeSensor
from slave.avoidance import Avoidance
from slave.collision import Contacts, crash_mode, disarm_after_crash
from slave.force_mode import ForceCommand, GroundForce
from slave.modes import (
    AIRBORNE,
    ModeConfig,
    ModeState,
    Observation,
    Transition,
    flight_controller_refused,
    step,
)
from slave.plant import Motors, Vehicle
from slave.reference import ReferenceShaper, RefR, guarded, map_reference
from slave.scan_sender import ScanSender
from slave.world import WorldConfig, WorldParts, room_r, world_parts

if TYPE_CHECKING:
    from slave.betaflight.vehicle import BetaflightVehicle

log = logging.getLogger(__name__)

#: Transitions and failsafe events kept for the summary (the counts are exact).
MAX_EVENTS_KEPT = 200

#: Modes whose reference goes through the slave's own box (landing must reach the floor).
GUARDED: frozenset[Mode] = frozenset({Mode.TAKEOFF, Mode.FLYING, Mode.HOLD})


@dataclass(frozen=True)
class SlaveConfig:
    """The ``[slave]`` config section, plus the real vehicle's envelope and the box.

    ``envelope`` (``[envelope]`` with ``[vehicle]``): the bounded slave law and the
    limits of the slave's own box; None flies the thesis's unbounded law without a box.
    ``workspace`` (``[workspace]``, V frame): the box the slave keeps its references in
    (None: no box). ``world`` (``[world]``, ``[sensor]``): the obstacles, what a collision
    does and the range sensor (None: the empty world of the box, no sensor).
    :func:`load_parts` fills all three from the config file.
    """

    rate_hz: float = same_as(SlaveSimConfig, "rate_hz")
    state_rate_hz: float = param(100.0, gt=0)
    integrator_dt_s: float = same_as(SlaveSimConfig, "integrator_dt_s")
    spin_s: float = param(2e-4, ge=0, doc="below the period 1/rate_hz")
    resync_after_periods: int = param(50, ge=1)
    idle_spin_fraction: float = param(0.3, ge=0, lt=1)
    realtime_priority: int = param(10, ge=1, le=99)
    backend: str = same_as(SlaveSimConfig, "backend")
    vehicle_backend: str = param("emulated", choices=VEHICLE_BACKENDS,
                                 doc='the real drone: "emulated" (the slave\'s own '
                                     'attitude loop) or "betaflight-sitl" (Betaflight\'s '
                                     'firmware in the loop, [betaflight]; --backend)')
    accept_from: str = param("master", doc='only references from this sender id ("" = any)')
    max_datagrams_per_tick: int = param(16, ge=1, le=4096)
    modes: ModeConfig = nested(ModeConfig)
    envelope: Envelope | None = derived(None)
    workspace: Workspace | None = derived(None)
    world: WorldParts | None = derived(None)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def state_every(self) -> int:
        """Control ticks per StateReport."""
        return max(1, round(self.rate_hz / self.state_rate_hz))

    @classmethod
    def from_section(cls, sec: Section) -> SlaveConfig:
        """``[slave]``, with the checks between keys (substeps, report rate, spin)."""
        check_not_a_vehicle_backend(sec)
        v = read_fields(cls, sec, only=[f for f in cls.__dataclass_fields__ if f != "modes"])
        rate, dt = v["rate_hz"], v["integrator_dt_s"]
        ratio = 1.0 / (rate * dt)
        if abs(ratio - round(ratio)) > 1e-6 * ratio or round(ratio) < 1:
            raise sec.fail("integrator_dt_s", f"must divide the control period 1/{rate:g} s "
                                              f"into whole substeps, got {dt:g} s")
        if v["state_rate_hz"] > rate:
            raise sec.fail("state_rate_hz", f"must be <= rate_hz ({rate:g}), "
                                            f"got {v['state_rate_hz']:g}")
        if not v["spin_s"] < 1.0 / rate:
            raise sec.fail("spin_s", f"must be < {1.0 / rate:g}, got {v['spin_s']:g}")
        return cls(**v, modes=ModeConfig.from_section(sec))


class Link(Protocol):
    """What the site needs from :class:`common.link.LinkEndpoint`."""

    @property
    def key(self) -> bytes | None: ...

    @property
    def stats(self) -> LinkStats: ...

    def poll(self, max_items: int = ...) -> list[Received]: ...

    def wait(self, timeout_s: float) -> bool: ...

    def send(self, payload: StateReport) -> object: ...

    @property
    def sender_id(self) -> str: ...

    def now_ns(self) -> int: ...

    def send_scan(self, chunk: ScanChunk) -> int: ...

    def snapshot(self) -> dict[str, Any]: ...


def load_parts(cf: ConfigFile) -> tuple[QuadParams, QuaternionGains, SlaveConfig]:
    """Vehicle, slave-controller gains and [slave] from one config file; the slave config
    carries the envelope (``[envelope]``, every key optional: defaults when absent) and
    the ``[workspace]`` box (none when the section is absent)."""
    params = QuadParams.from_section(cf.section("vehicle"))
    cfg = SlaveConfig.from_section(cf.section("slave", required=False))
    envelope = Envelope.from_section(params, cf.section("envelope", required=False))
    workspace = (Workspace.from_section(cf.section("workspace"))
                 if cf.has("workspace") else None)
    world = world_parts(cf, params, workspace, cfg.modes.ground_z_m,
                        cfg.modes.takeoff_altitude_m, envelope.box_margin_m)
    return (
        params,
        QuaternionGains.from_section(cf.section("controller.slave")),
        replace(cfg, envelope=envelope, workspace=workspace, world=world),
    )


class SlaveSite:
    """The remote site's state and its per-tick work; see the module docstring."""

    def __init__(self, cfg: SlaveConfig, params: QuadParams, gains: QuaternionGains,
                 link: Link, *, loop_stats: Callable[[], LoopStats] | None = None,
                 final_stats: Callable[[], LoopStats] | None = None,
                 ground: GroundForce | None = None,
                 vehicle: BetaflightVehicle | None = None,
                 timeline: ReferenceTimeline | None = None,
                 arrivals: deque[Received] | None = None,
                 buffer: PlayoutBuffer[Received] | None = None) -> None:
        self.cfg = cfg
        #: ``[link] playout = "timeline"``: the references' trajectory played at t − H
        #: (common.link.timeline) instead of the newest reference as it is, fed from the
        #: endpoint's ``arrivals`` (every genuine reference as it arrived)
        self.timeline = timeline
        self._arrivals = arrivals
        self.buffer = buffer  # the endpoint's playout buffer: what the report says of it
        self._timeline_session: int | None = None
        self._last_arrival_ns: int | None = None  # the newest reference heard (timeline)
        self._played: Played | None = None
        self._now_ns = 0
        self.ground = ground  # ground control (design §9): the master's F_u, slave.force_mode
        self.link = link
        #: the world made solid (None with a vehicle given: its own physics) and the sensor
        self.contacts, self.sensor = _world_of(cfg, params, emulated=vehicle is None)
        self.avoidance = (Avoidance(cfg.world.avoidance, params.radius_m,
                                    cfg.world.world.room_lo, cfg.world.world.room_hi)
                          if cfg.world is not None and cfg.world.avoidance is not None
                          else None)
        budget = cfg.world.scan_budget_bytes_per_s if cfg.world is not None else 0.0
        #: the scans down the link (wire v4), within [sensor] budget_bytes_per_s
        self.scan_sender = (ScanSender(self.sensor.spec, budget_bytes_per_s=budget,
                                       sender_id=link.sender_id, key=link.key,
                                       congestion=cfg.world.scan_congestion
                                       if cfg.world is not None else None)
                            if self.sensor is not None and budget > 0 else None)
        self._crash_landing = False
        #: the emulated drone, or one given (the Betaflight backend, slave.betaflight)
        self.vehicle: Vehicle | BetaflightVehicle = vehicle or Vehicle(
            params, gains, dt_s=cfg.integrator_dt_s, control_rate_hz=cfg.rate_hz,
            ground_z_m=cfg.modes.ground_z_m, idle_spin_fraction=cfg.idle_spin_fraction,
            backend=cfg.backend, max_step_s=5 * cfg.period_s, envelope=cfg.envelope,
            contacts=self.contacts,
        )
        ground_z_m = cfg.modes.ground_z_m
        ws, env = cfg.workspace, cfg.envelope
        #: The real [workspace] box in R (what max_outside_box_m is measured against).
        self.box_r: tuple[list[float], list[float]] | None = None
        #: The slave's own box: flying (floor margin) and take-off/hold (floor = ground).
        self.guard: BoxGuard | None = None
        self.guard_low: BoxGuard | None = None
        if ws is not None:
            lo, hi = box_v_to_r(ws.lo, ws.hi)
            self.box_r = (lo.tolist(), hi.tolist())
            if env is not None:
                self.guard = BoxGuard.from_workspace(ws.lo, ws.hi, env, ground_z_m)
                self.guard_low = self.guard.with_floor(ground_z_m)
        self.shaper = ReferenceShaper(cfg.modes)
        self.mode = ModeState()
        self._loop_stats = loop_stats
        self._final_stats = final_stats or loop_stats
        self._latest: Received | None = None
        self._arrived: list[Received] = []  # taken by idle() between ticks
        self._mapped: tuple[Received, RefR] | None = None
        self._target: tuple[RefR, RefR] | None = None
        self._boxed: tuple[RefR, BoxGuard, RefR, int] | None = None
        self._t_prev: float | None = None
        self._ticks = 0
        self._t0: float | None = None
        self.transitions: list[dict[str, Any]] = []
        self.failsafe_events: list[dict[str, Any]] = []
        self.transition_count = 0
        self.failsafe_count: Counter[str] = Counter()
        self.state_send_errors: Counter[str] = Counter()
        self.scan_send_errors: Counter[str] = Counter()
        self.poll_errors = 0
        self.unconfirmed = 0
        self.command_results: list[dict[str, Any]] = []
        self.command_refusals: Counter[str] = Counter()
        self._arm_refusals_seen = 0
        self.last_ref_age_ms: float | None = None
        self.control = "onboard"  # what was applied at the last tick (StateReport.control)
        # the envelope statistics of the summary
        self.time_box_s = 0.0
        self.time_speed_s = 0.0
        self.min_flying_altitude_m: float | None = None
        self.max_outside_box_m = 0.0
        self.ground_contacts_flying = 0

    # -- one control period --------------------------------------------------------
    def tick(self, t_s: float, now_ns: int) -> None:
        """One control period at tick time ``t_s`` (s) / ``now_ns`` (monotonic ns)."""
        if self._t0 is None:
            self._t0 = t_s
        dt = self.cfg.period_s if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        self._now_ns = now_ns
        self._played = None
        x = self.vehicle.state
        received = self._poll()
        pending: list[Received | None] = [*received] if received else [None]
        for rx in pending:
            self._advance_modes(t_s, now_ns, rx, x)
        self._after_collision(t_s, x)
        mode = self.mode.mode
        ref, guard = self._reference(received, t_s, dt, x)
        ref, gflags = self._keep_in_box(ref, guard)  # the one place the reference is guarded
        if guard is not None:
            ref = self._avoid(ref, x, t_s, dt, guard)
        self.vehicle.set_motors(self._motors_for(self.mode))
        if ref is not None or self.vehicle.streams:  # a firmware wants sensors always
            contacts = self.vehicle.ground_contacts
            speed_ticks = self.vehicle.drone.monitor_value(kern.M_SPEED)
            self.vehicle.step(ref, dt)  # type: ignore[arg-type]  # None: streams only
            step_s = min(dt, self.vehicle.max_step_s)
            if gflags & GUARD_BOX:
                self.time_box_s += step_s
            if (gflags & GUARD_SPEED
                    or self.vehicle.drone.monitor_value(kern.M_SPEED) > speed_ticks):
                self.time_speed_s += step_s
            if mode is Mode.FLYING:
                self.ground_contacts_flying += self.vehicle.ground_contacts - contacts
        self._sense(t_s)
        self._track(mode)
        self._ref_age(now_ns)
        state_tick = self._ticks % self.cfg.state_every == 0
        if state_tick:
            self._send_state(t_s)
        if self.scan_sender is not None:  # only right after a state: never delays one
            self._send_scans(t_s, after_state=state_tick)
        self._ticks += 1

    def idle(self, timeout_s: float, clock: Callable[[], float] = time.perf_counter) -> None:
        """Wait up to ``timeout_s`` for the next tick, taking datagrams as they arrive.

        The link stamps a datagram when it is polled, and that stamp is what the slave
        echoes back (with its hold time) and what its reference age starts from. Polling
        on arrival instead of at the next 2 ms tick keeps the loop's period out of the
        master's RTT and out of the reference age. Returns by the time it was given
        (one short poll past it at most); under a flood it decodes only in idle time.
        """
        end = clock() + timeout_s
        cap = 4 * self.cfg.max_datagrams_per_tick
        while True:
            left = end - clock()
            if left <= 0.0 or not self.link.wait(left):
                return
            try:
                self._arrived.extend(self.link.poll(2))
            except Exception:  # the link never raises by contract; never stop flying anyway
                self.poll_errors += 1
                log.exception("slave: link poll raised; continuing")
                return
            if len(self._arrived) > cap:  # only the newest references matter
                del self._arrived[:-cap]

    def _poll(self) -> list[Received]:
        try:
            out = self._arrived + self.link.poll(self.cfg.max_datagrams_per_tick)
        except Exception:  # the link never raises by contract; never stop flying anyway
            self.poll_errors += 1
            log.exception("slave: link poll raised; continuing")
            return []
        finally:
            self._arrived = []
        refs = [rx for rx in out if isinstance(rx.payload, Reference)]
        if self.scan_sender is not None:  # each echo of a state: the scans' delay signal
            for rx in refs:
                if rx.confirmed:
                    h = rx.header
                    self.scan_sender.echoed(rx.arrival_ns or rx.recv_ns, h.echo_stamp_ns,
                                            h.stamp_ns, h.echo_hold_ns)
        if self.link.key is not None:
            # Authenticated link: use only messages that echo this process's session, so
            # genuine datagrams recorded before it started (replays) cannot steer it.
            fresh = [rx for rx in refs if rx.confirmed]
            self.unconfirmed += len(refs) - len(fresh)
            refs = fresh
        if self.timeline is not None and self._arrivals:
            self._feed_timeline(self._arrivals)
        if refs:
            self._latest = refs[-1]
        return refs

    def _feed_timeline(self, arrivals: deque[Received]) -> None:
        """Every reference that arrived as a sample of the trajectory, at its send time in
        this clock (none before the clock offset is known), late ones included."""
        tl = self.timeline
        assert tl is not None
        while arrivals:
            rx = arrivals.popleft()
            if rx.header.session != self._timeline_session:
                if self._timeline_session is not None:
                    tl.reset()
                self._timeline_session = rx.header.session
            arrived = rx.arrival_ns or rx.recv_ns
            if self._last_arrival_ns is None or arrived > self._last_arrival_ns:
                self._last_arrival_ns = arrived
            if rx.one_way_ns is not None:
                tl.observe(arrived, rx.one_way_ns)
            r = rx.payload
            if rx.sent_local_ns is None or not isinstance(r, Reference):
                continue
            m = map_reference(r)
            tl.insert(TimelinePoint(rx.sent_local_ns, m.xi, m.xi_dot, m.q_psi))

    def _heard_ns(self, newest: Received) -> int:
        """When the master was last heard: the newest reference handed on, or, with the
        timeline, the newest to arrive (the buffer still holds what it orders; the link
        is alive as long as genuine references arrive, and the failsafe keeps the times
        it has without a buffer)."""
        a = self._last_arrival_ns
        return newest.recv_ns if a is None else max(newest.recv_ns, a)

    def _advance_modes(self, t_s: float, now_ns: int, rx: Received | None,
                       x: np.ndarray) -> None:
        latest = self._latest if rx is None else rx
        if latest is None:
            obs = Observation(t_s=t_s, position_r=_xyz(x),
                              on_ground=self._on_ground(x))
        else:
            r = latest.payload
            assert isinstance(r, Reference)
            newest = self._latest if self._latest is not None else latest
            obs = Observation(
                t_s=t_s,
                ref_age_s=max(0.0, (now_ns - self._heard_ns(newest)) / 1e9),
                session=latest.header.session,
                command=r.command,
                command_counter=r.command_counter,
                command_trusted=True,  # with a key, only confirmed messages get here
                position_r=_xyz(x),
                at_target=self.mode.mode is Mode.TAKEOFF and self.shaper.at_target(x[POS]),
                on_ground=self._on_ground(x),
            )
        before = self.mode
        self.mode, moves = step(self.cfg.modes, self.mode, obs)
        for tr in moves:
            self._record(tr)
        refusals = self.vehicle.arm_refusals
        if refusals > self._arm_refusals_seen:
            self._arm_refusals_seen = refusals
            self.mode = flight_controller_refused(self.mode)
        self._record_result(before, t_s)

    def _record_result(self, before: ModeState, t_s: float) -> None:
        """Log and keep every change of the command result (wire v3, PROTOCOL.md §6)."""
        m = self.mode
        if (m.last_counter, m.result, m.reason) == (
                before.last_counter, before.result, before.reason):
            return
        if m.result is CommandResult.NONE:
            return  # a new master session: nothing consumed yet
        t_rel = t_s - (self._t0 or 0.0)
        item = {"t_s": round(t_rel, 4), "counter": m.last_counter,
                "command": m.result_command.value, "result": m.result.value,
                "reason": m.reason, "mode": m.mode.value}
        if m.result in (CommandResult.REFUSED, CommandResult.ABORTED):
            self.command_refusals[f"{m.result.value}: {m.reason}"] += 1
            log.warning("slave: command %s (#%d) %s: %s (mode %s)", m.result_command.value,
                        m.last_counter, m.result.value, m.reason, m.mode.value)
        else:
            log.info("slave: command %s (#%d) %s", m.result_command.value, m.last_counter,
                     m.result.value)
        if len(self.command_results) < MAX_EVENTS_KEPT:
            self.command_results.append(item)

    def _reference(self, received: list[Received], t_s: float, dt: float, x: np.ndarray
                   ) -> tuple[RefR | None, BoxGuard | None]:
        """This tick's reference, before the box, and the guard it must pass.

        * flying, onboard: the master's reference mapped to R, through the flying box
          (floor margin);
        * flying, ground control: the reference that applies the master's F_u (the
          current state plus K_pt^-1 (F_u - m g)) or the fallback hold, through the flying
          box like the master's references: unchanged inside it, braking and pushing back
          at a wall or the floor margin;
        * take-off, hold (and flying before the first reference): made here, through the
          box with its floor at the ground (take-off starts there);
        * landing (must reach the floor) and the modes on the ground: no box.
        """
        virtual = self._virtual_r()
        mode = self.mode.mode
        # take-off heads for the master's reference kept in the flying box: an input of
        # the shaping, not the reference flown (that one passes the box below)
        target = self._takeoff_target(virtual) if mode is Mode.TAKEOFF else virtual
        shaped = self.shaper.update(self.mode, target, x[POS], t_s, dt)
        ref = self._ground_reference(shaped, received, t_s, x)
        if ref is not shaped:
            return ref, self.guard
        if shaped is None or mode not in GUARDED:
            return shaped, None
        return shaped, (self.guard if shaped is virtual else self.guard_low)

    def _keep_in_box(self, ref: RefR | None, guard: BoxGuard | None) -> tuple[RefR | None, int]:
        """``ref`` kept in the slave's own box by ``guard`` (None: not guarded), and the
        ``GUARD_*`` flags of what the box changed: the one place the tick's reference
        passes the box. The same reference object through the same guard (the master's
        reference between two messages) reuses the last result."""
        if ref is None or guard is None:
            return ref, 0
        last = self._boxed
        if last is not None and last[0] is ref and last[1] is guard:
            return last[2], last[3]
        out, flags = guarded(guard, ref)
        self._boxed = (ref, guard, out, flags)
        return out, flags

    def _after_collision(self, t_s: float, x: np.ndarray) -> None:
        """A collision that cut the motors takes the mode along (slave.collision): the
        drone falls as in landing, and is landed and disarmed once on the ground."""
        c = self.contacts
        if c is None:
            return
        if c.crashed:
            self._crash_landing = True
            self.mode, tr = crash_mode(self.mode, t_s, _xyz(x))
            if tr is not None:
                self._record(tr)
        elif self._crash_landing and self.mode.mode is not Mode.LANDING:
            self.mode = disarm_after_crash(self.mode)
            self._crash_landing = False

    def _sense(self, t_s: float) -> None:
        """The sensor's beams due by ``t_s`` at the drone's pose (scans stay here); a
        completed scan feeds the avoidance."""
        if self.sensor is None:
            return
        x = self.vehicle.state
        scan = self.sensor.advance(t_s, x)
        if scan is None:
            return
        if self.avoidance is not None:
            self.avoidance.sensed(scan, t_s, x)
        if self.scan_sender is not None:
            offset_ns = self.link.now_ns() - round(t_s * 1e9)  # sensor clock → link clock
            self.scan_sender.offer(scan, t_s, lambda t: round(t * 1e9) + offset_ns)

    def _send_scans(self, t_s: float, *, after_state: bool) -> None:
        assert self.scan_sender is not None
        try:
            self.scan_sender.send_due(t_s, self.link.send_scan, after_state=after_state)
        except (Rejected, ValueError, OSError) as exc:  # never stop flying for a scan
            self.scan_send_errors[type(exc).__name__] += 1
            if self.scan_send_errors[type(exc).__name__] == 1:
                log.error("slave: scan chunk not sendable (%s)", exc)

    def _avoid(self, ref: RefR | None, x: np.ndarray, t_s: float, dt: float,
               guard: BoxGuard) -> RefR | None:
        """The reference kept in ``guard``'s box bounded by the sensed obstacles
        (slave.avoidance; the box's heights win over its vertical bound)."""
        if ref is None or self.avoidance is None:
            return ref
        return self.avoidance.limit(ref, x, t_s, min(dt, self.vehicle.max_step_s),
                                    (float(guard.lo_m[2]), float(guard.hi_m[2])))

    def _virtual_r(self) -> RefR | None:
        """The newest master reference mapped to R (once per message); with the
        timeline, the trajectory at t − H once it has H and a sample (the newest as it is
        until then, and in ground control, whose predictor wants each reference as sent)."""
        rx = self._latest
        if rx is None:
            return None
        if (self.timeline is not None and isinstance(rx.payload, Reference)
                and rx.payload.control == "onboard"):
            if self._played is None:
                self._played = self.timeline.play(self._now_ns)
            p = self._played
            if p is not None:
                return RefR(p.xi, p.xi_dot, p.q_psi)
        if self._mapped is None or self._mapped[0] is not rx:
            assert isinstance(rx.payload, Reference)
            self._mapped = (rx, map_reference(rx.payload))
        return self._mapped[1]

    def _takeoff_target(self, virtual: RefR | None) -> RefR | None:
        """The master's reference kept in the flying box: what take-off heads for (once
        per message)."""
        if virtual is None or self.guard is None:
            return virtual
        if self._target is None or self._target[0] is not virtual:
            self._target = (virtual, guarded(self.guard, virtual)[0])
        return self._target[1]

    def _track(self, mode: Mode) -> None:
        """Envelope statistics of the real drone after this tick (Python floats: cheap)."""
        x = self.vehicle.drone.state if self.vehicle.motors is Motors.FLY else None
        if x is None:
            return
        p = x[POS].tolist()
        if self.box_r is not None:
            lo, hi = self.box_r
            d2 = 0.0
            for a, lo_a, hi_a in zip(p, lo, hi, strict=True):
                ex = lo_a - a if a < lo_a else (a - hi_a if a > hi_a else 0.0)
                d2 += ex * ex
            if d2 > 0.0:
                self.max_outside_box_m = max(self.max_outside_box_m, d2 ** 0.5)
        if mode is Mode.FLYING:
            h = p[2] - self.cfg.modes.ground_z_m
            if self.min_flying_altitude_m is None or h < self.min_flying_altitude_m:
                self.min_flying_altitude_m = h

    def _ground_reference(self, ref: RefR | None, received: list[Received], t_s: float,
                          x: np.ndarray) -> RefR | None:
        """In flying, under ground control: the reference that applies the master's F_u
        (or the fallback hold); else ``ref`` (slave.force_mode)."""
        g = self.ground
        if g is None:
            return ref
        if self.mode.mode is not Mode.FLYING:
            if g.command is not None or g.fallback is not None:
                g.reset()
            self.control = "onboard"
            return ref
        for rx in received:
            r = rx.payload
            assert isinstance(r, Reference)
            if r.control == "ground" and r.F_u is not None:
                m = map_reference(r)
                g.offer(ForceCommand(np.asarray(r.F_u), m.q_psi, m.xi, rx.header.seq), t_s)
        latest = self._latest.payload if self._latest is not None else None
        if g.fallback is None and not (isinstance(latest, Reference)
                                       and latest.control == "ground"):
            self.control = "onboard"
            return ref
        out = g.reference(x, t_s)
        if out is None:
            self.control = "onboard"
            return ref
        self.control = g.control
        return out

    def _on_ground(self, x: np.ndarray) -> bool:
        return bool(x[2] - self.cfg.modes.ground_z_m <= self.cfg.modes.touchdown_height_m)

    @staticmethod
    def _motors_for(ms: ModeState) -> Motors:
        if ms.mode in AIRBORNE:
            return Motors.FLY
        return Motors.SPIN if ms.mode is Mode.ARMED else Motors.OFF

    def _record(self, tr: Transition) -> None:
        t_rel = tr.t_s - (self._t0 or 0.0)
        item = {"t_s": round(t_rel, 4), "from": tr.source.value, "to": tr.target.value,
                "cause": tr.cause}
        if tr.source is not tr.target:
            self.transition_count += 1
            log.info("slave: %s -> %s (%s) at t=%.3f s", tr.source.value, tr.target.value,
                     tr.cause, t_rel)
            if len(self.transitions) < MAX_EVENTS_KEPT:
                self.transitions.append(item)
        if tr.cause.startswith(("link_lost", "master_restart")):
            self.failsafe_count[tr.cause] += 1
            log.warning("slave: failsafe %s at t=%.3f s (%s -> %s)", tr.cause, t_rel,
                        tr.source.value, tr.target.value)
            if len(self.failsafe_events) < MAX_EVENTS_KEPT:
                self.failsafe_events.append(item)

    def _ref_age(self, now_ns: int) -> None:
        """Age (ms) of the newest master reference at this step: receive delay plus the
        time it waited here (send stamps are CLOCK_MONOTONIC, exact on one host)."""
        if self._latest is None:
            self.last_ref_age_ms = None
            return
        if self._played is not None:  # what is known of the played instant (an outage
            age = (now_ns - self._played.known_ns) / 1e6  # makes it grow, as without)
        else:
            age = (now_ns - self._latest.sent_ns) / 1e6  # send time in this clock (§9)
        self.last_ref_age_ms = min(max(age, 0.0), MAX_MS)

    # -- reporting -----------------------------------------------------------------
    def report(self) -> StateReport:
        """The StateReport for the current state."""
        x = self.vehicle.state
        q = x[QUAT] / np.linalg.norm(x[QUAT])
        ls = self._loop_stats() if self._loop_stats is not None else None
        st = self.link.stats
        return StateReport(
            xi_r=tuple(x[POS]), xi_dot_r=tuple(x[VEL]), q_r=tuple(q), omega_r=tuple(x[OMEGA]),
            rotor_speeds_rad_s=tuple(self.vehicle.motor_commands),  # commanded (protocol doc)
            mode=self.mode.mode, failsafe=self.mode.failsafe, armed=self.mode.armed,
            loop_hz=ls.loop_hz_recent if ls else 0.0,
            period_error_p99_ms=ls.period_error_p99_ms if ls else 0.0,
            overruns=ls.overruns if ls else 0,
            ref_age_ms=self.last_ref_age_ms,
            refs_accepted=st.accepted,
            refs_rejected=sum(st.rejected.values()),
            command_ack=self.mode.last_counter,
            control=self.control,
            command_result=self.mode.result,
            command_reason=self.mode.reason,
            **self._playout_fields(),
        )

    def _playout_fields(self) -> dict[str, Any]:
        """What played this tick's reference (wire v5): the timeline, the buffer (while it
        holds), or nothing; the H shown is the one applied."""
        tl = self.timeline
        if self._played is not None and tl is not None and tl.H_ns is not None:
            c = tl.counts
            return {"playout": "timeline", "playout_ms": tl.H_ns / 1e6,
                    "late_fraction": c.late_fraction,
                    "extrapolated_fraction": c.extrapolated_fraction}
        b = self.buffer
        if b is not None and b.buffering and b.H_ns is not None:
            return {"playout": "buffer", "playout_ms": b.H_ns / 1e6,
                    "late_fraction": b.counts.late_fraction}
        return {}

    def _send_state(self, t_s: float) -> None:
        try:
            rep = self.report()
            errors = self.link.stats.send_errors
            msg = self.link.send(rep)
            if self.scan_sender is not None:
                if isinstance(msg, Message):  # its stamp: the chunks after it in flight
                    self.scan_sender.state_sent(msg.header.stamp_ns)
                if self.link.stats.send_errors > errors:
                    self.scan_sender.state_send_failed(t_s)  # congested: scans give way
        except Rejected as exc:  # a diverged simulation: report it, keep the loop alive
            self.state_send_errors[exc.reason] += 1
            if self.state_send_errors[exc.reason] == 1:
                log.error("slave: state report not sendable (%s); is the simulation "
                          "diverging? state %s", exc, self.vehicle.state.round(3).tolist())
        except (ValueError, OSError) as exc:
            self.state_send_errors[type(exc).__name__] += 1
            log.debug("slave: state send failed: %s", exc)

    def summary(self) -> dict[str, Any]:
        """The end-of-run summary (JSON-ready)."""
        snap = self.link.snapshot()
        ls = self._final_stats() if self._final_stats is not None else None
        x = self.vehicle.state
        return {
            "loop": ls.as_dict() if ls else None,
            "loop_hz": round(ls.loop_hz, 3) if ls else None,
            "period_error_p50_ms": round(ls.period_error_p50_ms, 4) if ls else None,
            "period_error_p99_ms": round(ls.period_error_p99_ms, 4) if ls else None,
            "overruns": ls.overruns if ls else None,
            "refs_accepted": snap["accepted"],
            "refs_rejected": snap["rejected"],
            "rejected_by_reason": snap["rejected_by_reason"],
            "link": {k: snap[k] for k in ("sent", "received", "lost", "sessions",
                                          "rtt_ms_p50", "one_way_ms_p50", "authenticated")},
            "delay": snap.get("delay"),
            "timeline": self.timeline.snapshot() if self.timeline is not None else None,
            "failsafe_events": dict(self.failsafe_count),
            "failsafe_log": self.failsafe_events,
            "mode_transitions": self.transition_count,
            "transitions": self.transitions,
            "commands_ignored": self.mode.ignored,
            "command_refusals": dict(self.command_refusals),
            "command_results": self.command_results,
            "refs_unconfirmed": self.unconfirmed + snap["rejected_by_reason"].get(
                "unconfirmed", 0),
            "final_mode": self.mode.mode.value,
            "final_failsafe": self.mode.failsafe,
            "armed": self.mode.armed,
            "final_position_r": [round(float(v), 4) for v in x[POS]],
            "ground_contacts": self.vehicle.ground_contacts,
            "state_send_errors": dict(self.state_send_errors),
            "backend": self.vehicle.backend,
            "vehicle_backend": self.cfg.vehicle_backend,
            "ground": self.ground.summary() if self.ground is not None else None,
            **self.envelope_summary(),
            **self.world_summary(),
        }

    def world_summary(self) -> dict[str, Any]:
        """The world and the sensor (docs/world.md): ``collisions``,
        ``min_obstacle_distance_m``, ``min_wall_distance_m``, ``time_within_safety_s``,
        ``world`` (None with a vehicle of its own physics: the Betaflight backend) and
        ``sensor`` (scans, rays, compute time per scan; None when off)."""
        out: dict[str, Any] = (self.contacts.summary() if self.contacts is not None else {
            "collisions": None, "min_obstacle_distance_m": None, "min_wall_distance_m": None,
            "time_within_safety_s": None, "world": None})
        s = self.sensor
        out["avoidance"] = (self.avoidance.summary() if self.avoidance is not None
                            else {"enabled": False})
        out["sensor"] = None if s is None else {
            "preset": s.spec.name, "rate_hz": s.spec.rate_hz, "rays_per_scan": s.rays_per_scan,
            **s.stats.as_dict(),
            "wire": None if self.scan_sender is None else {
                **self.scan_sender.summary(), "errors": dict(self.scan_send_errors)}}
        return out

    def envelope_summary(self) -> dict[str, Any]:
        """How hard the real drone met its envelope (design §8), JSON-ready.

        ``time_at_limits_s``: seconds of flight with each limit active —
        ``tilt``, ``thrust``, ``rate`` (the bounded law, counted per control tick:
        ticks × control period); ``box`` (the slave's box clamped the reference position
        or braked its velocity for a wall) and ``speed`` (the box's reference speed
        limit or the law's velocity-setpoint limit), per site tick.
        ``max_tilt_deg`` over every substep flown, ``min_flying_altitude_m`` the lowest
        height above the ground while in mode flying (None: never flew),
        ``max_outside_box_m`` the real drone's largest distance outside the
        [workspace] box (R frame), ``ground_contacts_flying`` floor contacts in flying.
        """
        d = self.vehicle.drone
        ticks = d.limit_ticks
        period = d.control_period_s
        env = self.cfg.envelope
        alt = self.min_flying_altitude_m
        return {
            "bounded_law": env is not None,
            "own_box": self.guard is not None,
            "tilt_max_deg": round(math.degrees(env.tilt_max_rad), 3) if env else None,
            "time_at_limits_s": {
                "tilt": round(ticks["tilt"] * period, 4),
                "thrust": round(ticks["thrust"] * period, 4),
                "rate": round(ticks["rate"] * period, 4),
                "box": round(self.time_box_s, 4),
                "speed": round(self.time_speed_s, 4),
            },
            "max_tilt_deg": round(math.degrees(d.max_tilt_rad), 3),
            "min_flying_altitude_m": None if alt is None else round(alt, 4),
            "max_outside_box_m": round(self.max_outside_box_m, 4),
            "ground_contacts_flying": self.ground_contacts_flying,
        }


def _world_of(cfg: SlaveConfig, params: QuadParams, emulated: bool
              ) -> tuple[Contacts | None, RangeSensor | None]:
    """The contacts of the emulated drone and the sensor from ``cfg.world`` (without
    one: the empty world of the box, on the defaults of [world], no sensor)."""
    parts = cfg.world
    if parts is None:
        from common.world.world import World

        lo, hi = room_r(cfg.workspace, cfg.modes.ground_z_m)
        parts = WorldParts(World.empty(lo, hi), WorldConfig(), None)
    wc = parts.cfg
    contacts = (Contacts(parts.world, params.radius_m, cut_motors=wc.on_collision == "cut",
                         safety_distance_m=wc.safety_distance_m) if emulated else None)
    sensor = (RangeSensor(parts.sensor, parts.world, parts.sensor_seed)
              if parts.sensor is not None else None)
    return contacts, sensor


def _xyz(x: np.ndarray) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def run(site: SlaveSite, loop: FixedRateLoop, should_stop: Callable[[], bool],
        clock_ns: Callable[[], int] = time.monotonic_ns) -> dict[str, Any]:
    """Tick ``site`` on ``loop`` until ``should_stop()``; returns the summary."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    while not should_stop():
        t = loop.wait()
        site.tick(t, clock_ns())
    out = site.summary()
    wall = time.perf_counter() - wall0
    out["cpu_percent"] = round(100.0 * (time.process_time() - cpu0) / wall, 1) if wall else None
    out["wall_s"] = round(wall, 3)
    return out
