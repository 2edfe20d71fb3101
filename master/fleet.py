"""The fleet: one master, one virtual drone, N real drones in formation (over Zenoh).

The pilot flies one virtual drone as always. Each vehicle ``i`` of ``[fleet] vehicles``
follows it at its formation offset d_i (``[fleet] offsets_m``, in the real frame R: x, y
horizontal, z up): vehicle i receives the references ξ_v + d_i,v (d_i,v = q_r←v* ⊗ d_i ⊗
q_r←v, the inverse of (3.11)) with the virtual drone's velocity, attitude and yaw, on
its own key expressions ``quadtele/<id>/ref`` and ``…/state``. Zenoh is the fleet's
transport (UDP stays one to one): one Zenoh session at the master carries every
vehicle's pair of keys; in peer mode the master listens on ``tcp/<master_host>:
zenoh_port`` and every slave connects to it (``link.zenoh_listener = "master"``), in
client mode everyone connects to the router.

:class:`FleetLink` puts the N vehicles behind the master's link interface
(:class:`master.link.MasterLink`: ``poll``, ``send``, ``wait``, ``snapshot``…), so the
session, its pilot and its command logic are those of one vehicle:

* ``poll`` takes every vehicle's state reports (per-vehicle phantom, link state,
  failsafe, error, flight log) and hands the session only the *leader's* — the first
  vehicle, in config order, whose link is up — with its offset taken off, so the
  session's phantom, error and pilot logic see "the formation" as one drone;
* ``send`` sends every vehicle its own reference, and fans each fleet-wide command out
  to every vehicle's own command channel (counters are per vehicle, acknowledged per
  vehicle); the session sees a command acknowledged once every vehicle whose link is up
  has acknowledged it, so one lost vehicle never blocks the others;
* :meth:`FleetLink.command` sends a command to one vehicle only (land it, hold it…);
* what the flight record keeps per vehicle (its state reports, its counted formation
  error) is handed out by :meth:`FleetLink.take_vehicle_records`, for the session's
  recorder tap to write.

A vehicle is *lost* when it has not reported for ``link_timeout_s`` (as the single link
is "down"); it stays in the summary and on the page as lost while the others fly on.
Every vehicle has its own :class:`~common.link.LinkEndpoint` (its own session, sequence
window and replay protection): a genuine datagram of one vehicle replayed on another's
key is refused there (it does not echo that slave's session).
"""

from __future__ import annotations

import dataclasses
import logging
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from common.config import ConfigError, Section
from common.link import (
    Command,
    CommandResult,
    LinkConfig,
    LinkEndpoint,
    Message,
    Mode,
    Received,
    Reference,
    StateReport,
)
from common.link.protocol import MessageType
from common.maths.frames import vector_r_to_v
from common.maths.quaternion import Array
from common.world.sensor import Scan
from master.command_results import CommandResults
from master.commands import CommandChannel
from master.link import MASTER_POLL_MAX, VehicleRecord
from master.state import ErrorStats, Phantom

if TYPE_CHECKING:
    from master.ui.snapshot import VehicleView

log = logging.getLogger(__name__)

_ID = re.compile(r"[A-Za-z0-9_\-]{1,32}")
VEHICLE_COMMANDS = {"arm": Command.ARM, "takeoff": Command.TAKEOFF, "land": Command.LAND,
                    "hold": Command.HOLD, "resume": Command.ARM, "disarm": Command.DISARM}
"""Commands for one vehicle; ``resume`` is the slave's re-arm (leaves hold, clears a
failsafe)."""


@dataclass(frozen=True)
class FleetConfig:
    """``[fleet]``: the vehicle ids and their formation offsets (R frame, m)."""

    vehicles: tuple[str, ...] = ()
    offsets_r_m: tuple[tuple[float, float, float], ...] = ()

    CONFIG_KEYS: ClassVar[tuple[str, ...]] = ("vehicles", "offsets_m")

    @classmethod
    def from_section(cls, sec: Section) -> FleetConfig:
        ids = sec.data.get("vehicles", [])
        if not isinstance(ids, list) or not ids or not all(
                isinstance(v, str) and _ID.fullmatch(v) for v in ids):
            raise sec.fail("vehicles", "must be a non-empty list of vehicle ids (1-32 "
                                       f"letters, digits, _ or -), got {ids!r}")
        if len(set(ids)) != len(ids):
            raise sec.fail("vehicles", f"has a repeated id: {ids!r}")
        raw = sec.data.get("offsets_m", [[0.0, 0.0, 0.0]] * len(ids))
        if not isinstance(raw, list) or len(raw) != len(ids):
            raise sec.fail("offsets_m", f"must list one [x, y, z] per vehicle ({len(ids)})")
        offsets = []
        for i, o in enumerate(raw):
            try:
                v = tuple(float(c) for c in o)
            except (TypeError, ValueError):
                v = ()
            if len(v) != 3 or not all(np.isfinite(v)):
                raise sec.fail("offsets_m", f"entry {i} must be [x, y, z] in metres, got {o!r}")
            offsets.append(v)
        return cls(tuple(ids), tuple(offsets))


class Queued(Protocol):
    """A transport that counts what it received and was not polled yet (Zenoh's)."""

    @property
    def pending(self) -> int: ...


@dataclass(frozen=True)
class SharedWakeup:
    """The one event every vehicle's transport sets when a datagram arrives, and those
    transports: :meth:`FleetLink.wait` sleeps on the event and looks at their queues."""

    event: threading.Event
    queues: tuple[Queued, ...]


@dataclass
class Vehicle:
    """One vehicle as the master sees it."""

    id: str
    offset_r: Array
    endpoint: Any  # LinkEndpoint (or a test double)
    commands: CommandChannel
    offset_v: Array = field(init=False)
    phantom: Phantom | None = None
    last_rx_s: float | None = None
    state: str = "waiting"  # waiting / up / lost
    errors: ErrorStats = field(default_factory=ErrorStats)
    states_received: int = 0
    failsafe_events: int = 0
    failsafe_kinds: dict[str, int] = field(default_factory=dict)
    lost_events: int = 0
    lost_at_s: list[float] = field(default_factory=list)
    modes_seen: list[str] = field(default_factory=list)
    error: Array | None = None
    results: CommandResults = field(default_factory=CommandResults)  # wire v3
    _last_failsafe: str = "ok"
    _tags: list[int | None] = field(default_factory=list)  # fleet counter of each push

    def __post_init__(self) -> None:
        self.offset_r = np.asarray(self.offset_r, float)
        self.offset_v = vector_r_to_v(self.offset_r)

    @property
    def acked(self) -> int | None:
        return None if self.phantom is None else self.phantom.report.command_ack

    def acked_fleet(self) -> int:
        """The newest fleet-wide command counter this vehicle has acknowledged."""
        n = self.acked or 0
        tags = [t for t in self._tags[:n] if t is not None]
        return max(tags, default=0)

    def push(self, cmd: Command, fleet_counter: int | None) -> None:
        self.commands.push(cmd)
        self._tags.append(fleet_counter)


class FleetLink:
    """N vehicles behind one :class:`master.link.MasterLink`."""

    def __init__(self, vehicles: Sequence[Vehicle], *, link_timeout_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic,
                 wakeup: SharedWakeup | None = None, session: Any = None) -> None:
        if not vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        self.vehicles = list(vehicles)
        self.by_id = {v.id: v for v in self.vehicles}
        self.link_timeout_s = link_timeout_s
        self.clock = clock
        self.leader = self.vehicles[0]
        self._t_s: float | None = None  # the session time of the last poll or send
        self._records: list[VehicleRecord] = []
        self._wakeup = wakeup  # None: wait on the leader's endpoint
        self._zenoh_session = session
        self._fleet_counter = 0
        self.events: list[tuple[float, str]] = []
        self.t0 = clock()

    # -- construction ------------------------------------------------------------------
    @classmethod
    def open(cls, lcfg: LinkConfig, fcfg: FleetConfig, *, command_repeats: int = 10,
             link_timeout_s: float = 0.5) -> FleetLink:
        """One Zenoh session (the master listens in peer mode; a client of the router in
        client mode) and an endpoint per vehicle on its own keys."""
        from common.link.zenoh_transport import ZenohTransport, open_session, tcp_endpoint

        if lcfg.transport != "zenoh":
            raise ConfigError("the fleet flies over Zenoh: set link.transport = \"zenoh\" "
                              "(or --transport zenoh); UDP stays one to one")
        lcfg.require_key_beyond_loopback()
        remote_ok = lcfg.key is not None
        if lcfg.zenoh_mode == "client":
            listen: list[str] = []
            connect = [tcp_endpoint(lcfg.router_host, lcfg.router_port, remote_ok=remote_ok)]
        else:
            listen = [tcp_endpoint(lcfg.bind_for("master"), lcfg.zenoh_port,
                                   remote_ok=remote_ok, bind=True)]
            connect = []
        zs = open_session(listen=listen, connect=connect, mode=lcfg.zenoh_mode,
                          multicast_scouting=lcfg.zenoh_multicast_scouting)
        ready = threading.Event()
        vehicles = []
        transports: list[ZenohTransport] = []
        try:
            for vid, off in zip(fcfg.vehicles, fcfg.offsets_r_m, strict=True):
                vc = dataclasses.replace(lcfg, vehicle=vid)
                t = ZenohTransport(vc.ref_key, vc.state_key, listen=listen, connect=connect,
                                   mode=lcfg.zenoh_mode, session=zs, ready=ready,
                                   queue_len=lcfg.zenoh_queue_len,
                                   max_datagram_bytes=lcfg.max_datagram_bytes)
                transports.append(t)
                ep = LinkEndpoint(t, sender_id="master", sends=MessageType.REFERENCE,
                                  key=lcfg.key, max_datagram_bytes=lcfg.max_datagram_bytes,
                                  accept_from="slave", rtt_window=lcfg.rtt_window,
                                  reject_log_interval_s=lcfg.reject_log_interval_s)
                vehicles.append(Vehicle(vid, np.array(off), ep, CommandChannel(command_repeats)))
        except BaseException:
            for v in vehicles:
                v.endpoint.close()
            zs.close()
            raise
        return cls(vehicles, link_timeout_s=link_timeout_s,
                   wakeup=SharedWakeup(ready, tuple(transports)), session=zs)

    def _now(self, t_s: float | None = None) -> float:
        """``t_s`` (the session's time) when given, else the last one given, else this
        link's own clock."""
        if t_s is not None:
            self._t_s = t_s
        return self._t_s if self._t_s is not None else self.clock() - self.t0

    # -- the master link interface ----------------------------------------------------
    @property
    def transport_name(self) -> str:
        return type(self.leader.endpoint.transport).__name__

    @property
    def key(self) -> bytes | None:
        return self.leader.endpoint.key

    def now_ns(self) -> int:
        """The leader endpoint's clock (the fleet's references are stamped in it)."""
        return self.leader.endpoint.now_ns()

    def delay_brief(self) -> dict[str, Any] | None:
        """None: every vehicle has its own clock estimate (see :meth:`delay_snapshot`)."""
        return None

    def delay_snapshot(self, *, fresh: bool = False) -> dict[str, Any]:
        """Clock offset, one-way delays and playout per vehicle (each its own estimate)."""
        return {v.id: v.endpoint.delay_snapshot(fresh=fresh) for v in self.vehicles}

    def clock_estimate(self) -> Any:
        """None: no one clock estimate for the fleet."""
        return None

    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(v.id for v in self.vehicles)

    def take_vehicle_records(self) -> list[VehicleRecord]:
        out, self._records = self._records, []
        return out

    def poll(self, t_s: float | None = None) -> list[Received]:
        raw: list[Received] = []
        t = self._now(t_s)
        leader = self.leader
        for v in self.vehicles:
            for rx in v.endpoint.poll(MASTER_POLL_MAX):
                rep = rx.payload
                if not isinstance(rep, StateReport):
                    continue
                self._on_report(v, rep, t)
                if v is leader:
                    raw.append(rx)
        self._update_states(t)  # then the ack: over every vehicle heard in this poll
        return [self._as_leader(leader, rx) for rx in raw]

    def _on_report(self, v: Vehicle, rep: StateReport, t: float) -> None:
        v.phantom = Phantom.of(t, rep)
        v.last_rx_s = t
        v.states_received += 1
        if not v.modes_seen or v.modes_seen[-1] != rep.mode.value:
            v.modes_seen.append(rep.mode.value)
        if rep.failsafe != v._last_failsafe:
            if rep.failsafe != "ok":
                v.failsafe_events += 1
                v.failsafe_kinds[rep.failsafe] = v.failsafe_kinds.get(rep.failsafe, 0) + 1
                log.warning("fleet: %s failsafe %s (mode %s)", v.id, rep.failsafe,
                            rep.mode.value)
            v._last_failsafe = rep.failsafe
        out = v.results.observe(t, v.commands.name_of, rep.command_ack,
                                rep.command_result, rep.command_reason)
        if out is not None and out.failed:
            log.warning("fleet: %s %s (command #%d, mode %s)", v.id, out.sentence(),
                        out.counter, rep.mode.value)
        self._records.append(VehicleRecord(v.id, t, phantom=v.phantom))

    def _as_leader(self, v: Vehicle, rx: Received) -> Received:
        """The leader's report with its offset taken off and the fleet-wide ack."""
        rep = rx.payload
        assert isinstance(rep, StateReport)
        # the ack is the fleet's; the leader's result is of its own counter, so it stays
        # with the vehicle (Vehicle.results) and the session sees none
        rep = dataclasses.replace(rep, xi_r=tuple(np.subtract(rep.xi_r, v.offset_r)),
                                  command_ack=self.fleet_ack(),
                                  command_result=CommandResult.NONE, command_reason="")
        return Received(Message(rx.message.header, rep, rx.message.version), rx.recv_ns,
                        rx.confirmed)

    def _update_states(self, t: float) -> None:
        for v in self.vehicles:
            if v.last_rx_s is None:
                continue
            up = t - v.last_rx_s <= self.link_timeout_s
            new = "up" if up else "lost"
            if new != v.state:
                if new == "lost":
                    v.lost_events += 1
                    v.lost_at_s.append(round(t, 3))
                    log.warning("fleet: %s lost (no report for %.2f s)", v.id,
                                t - v.last_rx_s)
                elif v.state == "lost":
                    log.info("fleet: %s back", v.id)
                self.events.append((t, f"{v.id} {new}"))
                v.state = new
        if self.leader.state != "up":
            for v in self.vehicles:
                if v.state == "up":
                    log.info("fleet: leader %s -> %s", self.leader.id, v.id)
                    self.events.append((t, f"leader {v.id}"))
                    self.leader = v
                    break

    def fleet_ack(self) -> int:
        """The newest fleet-wide command every vehicle whose link is up acknowledged."""
        up = [v for v in self.vehicles if v.state == "up"] or [self.leader]
        return min(v.acked_fleet() for v in up)

    def send(self, ref: Reference, *, t_s: float | None = None,
             flight_on: bool = False) -> Message:
        """Every vehicle its own reference; ``flight_on``: count the formation errors."""
        t = self._now(t_s)
        if ref.command_counter > self._fleet_counter:  # a new fleet-wide command
            self._fleet_counter = ref.command_counter
            for v in self.vehicles:
                v.push(ref.command, ref.command_counter)
        xi_v = np.asarray(ref.xi_v, float)
        msg: Message | None = None
        for v in self.vehicles:
            # a vehicle never heard has acknowledged nothing: its commands wait for it
            # (the fixed-repeat fallback of a lone slave would let a late one miss the
            # arm and then ignore the take-off)
            cmd, n = v.commands.next(0 if v.acked is None else v.acked)
            m = v.endpoint.send(Reference(tuple(xi_v + v.offset_v), ref.xi_dot_v, ref.q_v,
                                          ref.q_vpsi, cmd, n, pilot=ref.pilot))
            self._track_error(v, xi_v, t, flight_on)
            if v is self.leader:
                msg = m
        assert msg is not None
        return msg

    def _track_error(self, v: Vehicle, xi_v: Array, t: float, flight_on: bool) -> None:
        ph = v.phantom
        v.error = None if ph is None else xi_v + v.offset_v - ph.xi_v
        if (flight_on and v.error is not None and v.state == "up"
                and ph is not None and ph.report.mode is Mode.FLYING):
            v.errors.add_vector(v.error)
            self._records.append(VehicleRecord(v.id, t, error=v.error))

    def wait(self, timeout_s: float) -> bool:
        w = self._wakeup
        if w is None:
            return self.leader.endpoint.wait(timeout_s)
        if any(q.pending for q in w.queues):
            return True
        w.event.wait(max(0.0, timeout_s))
        w.event.clear()
        return any(q.pending for q in w.queues)

    def drain_scans(self) -> list[Scan]:
        """The leader's scans (each vehicle's scans are in its own slave's frame R)."""
        return self.leader.endpoint.drain_scans()

    def snapshot(self) -> dict[str, Any]:
        """The leader's link statistics, with the rejections of every vehicle summed."""
        snap = dict(self.leader.endpoint.snapshot())
        by_reason: dict[str, int] = {}
        total = 0
        for v in self.vehicles:
            s = v.endpoint.snapshot() if v is not self.leader else snap
            total += int(s.get("rejected", 0))
            for k, n in s.get("rejected_by_reason", {}).items():
                by_reason[k] = by_reason.get(k, 0) + n
        snap["rejected"], snap["rejected_by_reason"] = total, by_reason
        snap["leader"] = self.leader.id
        return snap

    def close(self) -> None:
        for v in self.vehicles:
            v.endpoint.close()
        if self._zenoh_session is not None:
            self._zenoh_session.close()
            self._zenoh_session = None

    # -- the fleet's own interface ----------------------------------------------------
    def command_vehicle(self, vehicle: str, name: str) -> bool:
        """:meth:`command` to one vehicle; False for "all" (every vehicle: that is the
        session's own command, so the virtual drone follows)."""
        if vehicle == "all":
            return False
        self.command(vehicle, name)
        return True

    def command(self, target: str, name: str) -> None:
        """``name`` (arm, takeoff, land, hold, resume, disarm) to vehicle ``target`` only."""
        v = self.by_id.get(target)
        if v is None:
            raise ValueError(f"no vehicle {target!r}; the fleet has {', '.join(self.by_id)}")
        if name not in VEHICLE_COMMANDS:
            raise ValueError(f"unknown vehicle command {name!r}; one of "
                             f"{', '.join(VEHICLE_COMMANDS)}")
        v.push(VEHICLE_COMMANDS[name], None)
        self.events.append((self._now(), f"{target} {name}"))
        log.info("fleet: %s to %s", name, target)

    def vehicle_views(self) -> tuple[VehicleView, ...]:
        """Per vehicle, what the page shows: id, link state, mode, failsafe, the phantom
        (true position and attitude in V), the formation error and the leader."""
        from master.ui.snapshot import VehicleView  # the page's type, with the page

        out = []
        for v in self.vehicles:
            ph = v.phantom
            out.append(VehicleView(
                v.id, v.state, "unknown" if ph is None else ph.report.mode.value,
                "none" if ph is None else ph.report.failsafe,
                None if ph is None else ph.xi_v, None if ph is None else ph.q_v,
                None if v.error is None else float(np.linalg.norm(v.error)),
                v is self.leader))
        return tuple(out)

    def summary(self) -> dict[str, Any]:
        """Per vehicle: link state, lost events, failsafes, formation error, final mode."""
        vs = {}
        for v in self.vehicles:
            ph = v.phantom
            snap = v.endpoint.snapshot()
            vs[v.id] = {
                "offset_r_m": v.offset_r.round(4).tolist(),
                "link": v.state, "lost_events": v.lost_events, "lost_at_s": v.lost_at_s,
                "states_received": v.states_received,
                "rms_position_error_m": None if v.errors.rms is None else round(v.errors.rms, 4),
                "max_position_error_m": round(v.errors.max, 4) if v.errors.n else None,
                "error_samples": v.errors.n,
                "failsafe_events": v.failsafe_events, "failsafe_kinds": v.failsafe_kinds,
                "final_mode": None if ph is None else ph.report.mode.value,
                "armed": None if ph is None else ph.report.armed,
                "modes_seen": v.modes_seen,
                "commands_issued": [c for _, c in v.commands.issued],
                **v.results.summary(),
                "link_rtt_ms_p50": snap.get("rtt_ms_p50"),
                "datagrams_rejected": snap.get("rejected"),
            }
        return {"vehicles": vs, "leader": self.leader.id,
                "lost": [v.id for v in self.vehicles if v.state == "lost"],
                "events": [(round(t, 3), e) for t, e in self.events]}


class FleetSlaves:
    """``--spawn-slave`` with a fleet: one ``python -m slave`` per vehicle, each with its
    vehicle id (its keys) and connecting to the master's Zenoh listener (peer mode).

    ``alive()`` is True while *any* of them runs: one vehicle lost is not the end of
    the flight."""

    def __init__(self, config: str, fcfg: FleetConfig, *, overrides: Sequence[str],
                 log_dir: Any, summary_stem: Any) -> None:
        from pathlib import Path

        from master.spawn import SlaveProcess

        stem = Path(summary_stem)
        self.slaves = {
            vid: SlaveProcess(config, "zenoh", summary=stem.with_suffix(f".{vid}.json"),
                              overrides=[*overrides, f'link.vehicle="{vid}"',
                                         'link.zenoh_listener="master"'],
                              log_file=Path(log_dir) / f"slave-{vid}.log")
            for vid in fcfg.vehicles}

    def start(self) -> FleetSlaves:
        for s in self.slaves.values():
            s.start()
        return self

    @property
    def pid(self) -> str:
        return ", ".join(f"{vid} {s.pid}" for vid, s in self.slaves.items())

    @property
    def log_path(self) -> str:
        return ", ".join(str(s.log_path) for s in self.slaves.values())

    @property
    def realtime(self) -> bool:
        """False: the fleet's slaves run at normal priority (no ``--realtime`` passed)."""
        return False

    def alive(self) -> bool:
        return any(s.alive() for s in self.slaves.values())

    def exit_code(self) -> int | None:
        """The first vehicle's exit code (the fleet ends when every one has exited)."""
        return next(iter(self.slaves.values())).exit_code()

    def stop(self, timeout_s: float = 5.0) -> None:
        for s in self.slaves.values():
            s.stop(timeout_s)

    def summary(self) -> dict[str, Any]:
        return {vid: s.summary() for vid, s in self.slaves.items()}
