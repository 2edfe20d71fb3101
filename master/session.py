"""The master's teleoperation loop: pilot → virtual drone → link → slave → phantom.

One :class:`MasterSession` owns everything one period touches: the virtual drone, the
pilot, the bilateral coupling, the link (:class:`master.link.MasterLink`), the delay
compensation, the predictive display, the recorder tap and the operator's cues.
:meth:`MasterSession.tick` is one period of the reference rate (100 Hz):

1. drain the link: every accepted :class:`~common.link.StateReport` is mapped back into
   V with q_r←v* — ξ_r,v = q_r←v* ⊗ ξ_r ⊗ q_r←v, q_r,v = q_r←v* ⊗ q_r ⊗ q_r←v (inverse of
   (3.11)–(3.12)) — and becomes the phantom;
2. the operator's commands (page, joystick buttons, scripted pilot requests);
3. the pilot decides the sticks; the virtual drone integrates them at ``sim_rate_hz``
   until it has caught up with the wall clock;
4. the position error e = ξ_v − ξ_r,v (V frame) is accumulated once the flight is on;
5. one :class:`~common.link.Reference` (ξ_v, ξ̇_v, q_v, q_vψ, command, counter, and
   what the compensation adds) is built and sent;
6. the predictive display forecasts the real drone to now, the recorder tap writes the
   period, and the tactile cue follows the error.

Commands are queued; the next one goes out only when the slave has acknowledged the
current counter (before its first state report: after ``command_repeats`` references).
The latest (command, counter) pair keeps riding in every packet, so a lost or reordered
datagram never loses a command and the slave acts on each counter once.

The time source is injectable (``clock``) and nothing here sleeps: :mod:`master.run`
does the pacing, so tests can drive a session tick by tick.

The helpers get explicit inputs, never the session: :class:`master.record.tap.
RecorderTap` (what is written), :func:`master.record.summary.session_summary` (from
:meth:`MasterSession.facts`), :class:`master.delay_compensation.Compensation`;
the operator page (:mod:`master.ui.bridge`) uses only the public methods and
properties below.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from common.config import ConfigFile, read_fields
from common.control.stick_autopilot import Setpoint
from common.control.virtual_pid import Sticks
from common.link import LinkConfig, LinkEndpoint, Mode, Received, Reference, StateReport
from common.maths.quaternion import Array
from common.sim.loops import VirtualSimConfig
from common.stats import RollingWindow
from master.build import build_coupling, build_drone, build_pilot
from master.command_results import CommandResults
from master.commands import LINK_COMMANDS, CommandChannel
from master.config import MasterConfig
from master.delay_compensation import Compensation
from master.link import MasterLink, as_master_link
from master.pilots.pilot import Pilot, PilotContext
from master.record.summary import SLAVE_TIMING_REPORTS, SessionFacts, session_summary
from master.record.tap import LINK_STATS_EVERY_TICKS, RecorderTap, Sink
from master.slave_watch import SlaveWatch
from master.state import Counters, ErrorStats, PendingErrors, Phantom
from master.virtual_drone import VirtualDrone

if TYPE_CHECKING:
    from master.map import MapOwner
    from master.prediction import PredictedPhantom, PredictiveDisplay
    from master.ui.snapshot import LinkState, VehicleView

log = logging.getLogger(__name__)

#: The slave's modes in which a disarm must wait for the touch-down.
AIRBORNE_MODES = (Mode.LANDING, Mode.TAKEOFF, Mode.FLYING, Mode.HOLD)
#: The slave's modes in which it is down and a held-back disarm goes out.
DOWN_MODES = (Mode.LANDED, Mode.ARMED, Mode.IDLE)


class TickCue(Protocol):
    """An operator cue that follows every period (the joystick's rumble)."""

    def on_tick(self, t_s: float, pilot: str, error: Array | None, failsafe: str,
                link_state: str, obstacle_m: float | None = None) -> None: ...


class MasterSession:
    """Everything the master does, one :meth:`tick` at a time."""

    def __init__(self, cf: ConfigFile, *, pilot: str | Pilot,
                 link: MasterLink | LinkEndpoint | None,
                 clock: Callable[[], float] = time.monotonic,
                 recorder: Sink | None = None,
                 drone: VirtualDrone | None = None,
                 display: PredictiveDisplay | None = None) -> None:
        self.cf = cf
        self.cfg = MasterConfig.from_section(cf.section("master", required=False))
        self.drone: VirtualDrone = drone if drone is not None else build_drone(cf)
        virtual = VirtualSimConfig.from_section(cf.section("virtual", required=False))
        self.sim_dt = virtual.sim_dt_s
        self.pilot = build_pilot(cf, pilot, self.drone.pid) if isinstance(pilot, str) else pilot
        self.link: MasterLink | None = as_master_link(link)
        self.clock = clock
        self.display = display  # the predictive display (master/prediction.py), or None
        self.recording = RecorderTap(
            recorder, () if self.link is None else self.link.vehicle_ids())
        self.cue: TickCue | None = None  # the tactile cue (master/pilots/rumble.py)
        self.latest_rx: Received | None = None  # the last message the link accepted
        self.commands = CommandChannel(self.cfg.command_repeats)
        self.results = CommandResults()  # what the slave made of them (wire v3)
        self.errors = ErrorStats()
        self.counters = Counters()
        self.phantom: Phantom | None = None
        self.error: Array | None = None
        self.path_length_m = 0.0
        self.flight_on = False
        self.flight_over = False
        self.t0 = clock()
        self.t_sim = 0.0
        self._last_pos = self.drone.position
        self._last_failsafe = "ok"
        # the slave's own timing as it reports it, the latest reports only
        self.slave_loop_hz_reports = RollingWindow(SLAVE_TIMING_REPORTS)
        self.slave_period_p99_reports = RollingWindow(SLAVE_TIMING_REPORTS)
        self.setpoint: Setpoint | None = None
        self.events: list[tuple[float, str]] = []
        self.stopped = False
        self._late_logged = -math.inf
        self.control_dt = 1.0 / read_fields(LinkConfig, cf.section("link", required=False),
                                            only=["rate_hz"])["rate_hz"]
        self.max_catch_up_s = 0.5
        self._next_pilot_t = 0.0
        self._sticks: Sticks | None = None
        self.coupling = build_coupling(cf, self.drone)  # [bilateral], None when off
        self.transport_name = "none" if self.link is None else self.link.transport_name
        self.compensation = Compensation(cf, self.control_dt)  # [control]: lead, F_u, errors
        env = self.drone.envelope
        self.handoff_height_m = env.floor_margin_m if env is not None else 0.0
        self.landing_handed_off = False
        self.disarm_pending = False
        # the slave process behind one link: silence and restarts (a fleet: per vehicle)
        self.watch = (SlaveWatch(self.cfg.slave_silence_s)
                      if self.link is not None and not self.link.vehicle_ids() else None)
        self.pending_errors = PendingErrors(self.errors)  # confirmed by the next report
        # the occupancy map from the slave's scans (master/map.py), set by the wiring
        # when the link brings scans; ticked with the period, drawn by the page
        self.map: MapOwner | None = None

    # -- time ---------------------------------------------------------------------
    def restart_clock(self) -> None:
        """Start the session time now (after slow start-up work such as the page)."""
        self.t0 = self.clock()
        self.t_sim = 0.0
        self._next_pilot_t = 0.0

    def now(self) -> float:
        """Seconds since the session started."""
        return self.clock() - self.t0

    @property
    def sticks(self) -> Sticks | None:
        """The sticks the virtual drone flew over the last tick (after the coupling);
        None before the pilot's first decision."""
        return self._sticks

    # -- link state ---------------------------------------------------------------
    @property
    def link_up(self) -> bool:
        return (self.phantom is not None
                and self.now() - self.phantom.t_s <= self.cfg.link_timeout_s)

    @property
    def link_state(self) -> LinkState:
        if self.phantom is None:
            return "waiting"
        return "up" if self.link_up else "down"

    @property
    def slave_armed(self) -> bool:
        return self.phantom is not None and self.phantom.report.armed

    @property
    def slave_mode(self) -> str:
        return self.phantom.report.mode.value if self.phantom is not None else "unknown"

    def _reported_mode(self) -> Mode | None:
        """The slave's mode in its last report (None before any)."""
        return self.phantom.report.mode if self.phantom is not None else None

    def link_snapshot(self) -> dict[str, Any]:
        """The master endpoint's link statistics (:mod:`common.link.stats`); {} without
        a link."""
        return self.link.snapshot() if self.link is not None else {}

    def delay_brief(self) -> dict[str, Any]:
        """Clock offset, one-way delays and playout in brief (:mod:`common.link.clock`);
        {} when the link has none (no link, or a fleet)."""
        brief = self.link.delay_brief() if self.link is not None else None
        return brief if brief is not None else {}

    def fleet_views(self) -> tuple[VehicleView, ...]:
        """One view per vehicle with a fleet link (:mod:`master.fleet`), else ()."""
        return self.link.vehicle_views() if self.link is not None else ()

    @property
    def prediction(self) -> PredictedPhantom | None:
        """The predictive display's latest forecast; None without one or before the
        first state report."""
        if self.display is None or self.phantom is None:
            return None
        return self.display.latest

    # -- what the page shows and records --------------------------------------------
    @property
    def pilot_name(self) -> str:
        return self.pilot.name

    def drawn_reference(self) -> tuple[Array | None, Array | None]:
        """(path, target) the page draws besides the vehicles: the scripted square's
        reference path and the click-to-fly target, each None when the pilot has none."""
        name = self.pilot.name
        return (self.pilot.reference_path() if name == "square" else None,
                self.pilot.target() if name == "click" else None)

    @property
    def recorder(self) -> Sink | None:
        """The flight recorder written to now (None when not recording)."""
        return self.recording.sink

    def start_recording(self, sink: Sink) -> None:
        """Record the flight into ``sink`` from now on (the page's *Record* switch)."""
        self.recording.attach(sink)
        if self.map is not None:
            self.map.restart_recording()  # the new record's map starts with a keyframe

    def stop_recording(self) -> Sink | None:
        """Stop recording; returns the sink that was written to (the caller closes it)."""
        return self.recording.detach()

    # -- commands -----------------------------------------------------------------
    def request(self, name: str) -> None:
        """A link command from a pilot or the operator: arm, takeoff, land, hold, disarm.

        Two rules keep the real drone safe at the end of a flight (design §8):
        a landing already handed to the slave (:meth:`_hand_off_landing`) is not sent
        twice, and a disarm waits until the slave reports it is down (the slave ignores
        a disarm while it is still landing, so sending it early would leave it armed).
        """
        if name in ("arm", "takeoff") and self.link is not None and self.phantom is None:
            # a command pressed before any slave answered would wait in the one command
            # slot and be overwritten by the next (an Arm lost under a Take off): refuse
            # it here, where the pilot sees why
            out = self.results.refused_here(self.now(), name, "no link to the real drone "
                                            "yet (wait for Link: up, then press it again)")
            log.warning("%s", out.sentence())
            return
        if name in ("arm", "takeoff", "hold"):
            self.landing_handed_off = False
            self.disarm_pending = False
        if name == "arm":
            self.drone.armed = True
        elif name == "disarm":
            if not self.drone.on_ground:
                out = self.results.refused_here(self.now(), "disarm",
                                                "the virtual drone is in the air (land first)")
                log.warning("%s", out.sentence())
                return
            self.drone.armed = False
            if self.link is not None and self._reported_mode() in AIRBORNE_MODES:
                self.disarm_pending = True
                log.info("disarm waits for the slave to touch down (mode %s)",
                         self.slave_mode)
                return
        if name == "land" and self.landing_handed_off:
            if self.flight_on and self.drone.on_ground:
                self._end_flight()
            return
        if name == "land" and self.flight_on and self.drone.on_ground:
            self._end_flight()
        if name in LINK_COMMANDS:
            self.commands.push(LINK_COMMANDS[name])
            self.events.append((self.now(), name))
            log.info("command %s (counter %d)", name, self.commands.counter + self.commands.pending)

    def _end_flight(self) -> None:
        self.flight_on = False
        self.flight_over = True
        self.events.append((self.now(), "flight_over"))

    def pilot_context(self) -> PilotContext:
        d = self.drone
        return PilotContext(self.t_sim, d.state, d.armed, d.on_ground, self.link_up,
                            self.slave_armed,
                            "ok" if self.phantom is None else self.phantom.report.failsafe,
                            slave_restarted=self.watch is not None and self.watch.restarted)

    def operator(self, name: str, *, target: Array | None = None, pilot: str | None = None
                 ) -> None:
        """An operator request from the page or the CLI."""
        if name in ("arm", "disarm"):
            self.request(name)
        elif name in ("takeoff", "land", "hold", "resume"):
            self.pilot.command(name, self.pilot_context())
        elif name == "goto" and target is not None:
            if self.pilot.name != "click":
                self.switch_pilot("click")
            self.pilot.command("goto", self.pilot_context(), target=target)
        elif name == "pilot" and pilot:
            self.switch_pilot(pilot)

    def operator_for_vehicle(self, vehicle: str, name: str) -> bool:
        """A flight command from the page for one vehicle of a fleet only; False (and
        nothing done) without a fleet link, where every command is for the one vehicle,
        and for ``vehicle == "all"`` (the session's own command: :meth:`operator`)."""
        if self.link is None:
            return False
        try:
            return self.link.command_vehicle(vehicle, name)
        except ValueError as exc:  # an unknown vehicle or command: said, not fatal
            log.warning("%s", exc)
        return True

    def switch_pilot(self, name: str) -> None:
        if name == self.pilot.name:
            return
        try:
            new = build_pilot(self.cf, name, self.drone.pid)
        except (ValueError, RuntimeError) as exc:
            log.warning("cannot switch to pilot %s: %s", name, exc)
            return
        if name == "joystick":
            from master.pilots.gamepad import HotplugJoystick
            from master.pilots.joystick import JoystickPilot

            assert isinstance(new, JoystickPilot)
            try:  # without a pad: the page says so, and the first one plugged in is taken
                new.reader = HotplugJoystick(new.jcfg.index).read
            except Exception as exc:  # no SDL joystick backend
                log.warning("cannot switch to the joystick: %s", exc)
                return
        new.done = self.pilot.done and name in ("square",)
        log.info("pilot %s -> %s", self.pilot.name, name)
        self.pilot = new

    # -- one period -----------------------------------------------------------------
    def poll_link(self) -> None:
        if self.link is None:
            return
        for rx in self.link.poll(self.now()):
            self.latest_rx = rx
            rep = rx.payload
            if not isinstance(rep, StateReport):
                continue
            self.counters.states_received += 1
            self.pending_errors.confirm()  # the slave was alive over the held samples
            self.phantom = Phantom.of(self.now(), rep)
            self._command_result(rep)
            if self.watch is not None:
                for ev in self.watch.on_report(self.now(), rx.message.header.session,
                                               rep.mode.value):
                    self._slave_event(ev)
            down = self.watch is not None and self.watch.restarted  # not flying yet
            self.compensation.on_report(rx, self.flight_on and not down)
            self.counters.slave_modes[rep.mode.value] = \
                self.counters.slave_modes.get(rep.mode.value, 0) + 1
            if rep.failsafe != self._last_failsafe:
                if rep.failsafe != "ok":
                    self.counters.failsafe_events += 1
                    k = self.counters.failsafe_kinds
                    k[rep.failsafe] = k.get(rep.failsafe, 0) + 1
                    log.warning("slave failsafe: %s (mode %s)", rep.failsafe, rep.mode.value)
                self._last_failsafe = rep.failsafe
            if rep.loop_hz > 0:
                self.slave_loop_hz_reports.append(rep.loop_hz)
                self.slave_period_p99_reports.append(rep.period_error_p99_ms)
            self.recording.real_state(self.now(), self.phantom)

    def _command_result(self, rep: StateReport) -> None:
        """Log what the slave made of a command (a refusal or abort as a warning)."""
        out = self.results.observe(self.now(), self.commands.name_of, rep.command_ack,
                                   rep.command_result, rep.command_reason)
        if out is None:
            return
        self.events.append((self.now(), f"command_{out.result.value}"))
        if out.failed:
            log.warning("the real drone %s (command #%d, mode %s)", out.sentence(),
                        out.counter, rep.mode.value)
        else:
            log.info("the real drone: %s (command #%d)", out.sentence(), out.counter)

    def _slave_event(self, event: str) -> None:
        """Say what :class:`master.slave_watch.SlaveWatch` saw (log, flight record)."""
        w = self.watch
        assert w is not None
        self.events.append((self.now(), f"slave_{event}"))
        if event == "silent":
            self.pending_errors.drop()  # measured against a slave that was gone
            log.warning("no state from the slave for %.1f s: the real drone holds by itself "
                        "and lands if it stays so; check the slave process and the link",
                        w.hold_s)
        elif event == "back":
            log.warning("state from the slave again")
        elif event == "restarted":
            what = ("the scripted pilot holds its mission and takes it off again"
                    if self.pilot.auto_rearm else "press Arm, then Take off")
            log.warning("the real drone restarted (a new slave session) and is on the "
                        "ground: take off again (%s)", what)
        elif event == "flying_again":
            log.warning("the restarted real drone flies again")

    def tick(self) -> None:
        """One period: link in, pilot and simulation up to now, error, reference out.

        The simulation catches up with the wall clock in ``sim_dt`` steps and the pilot
        decides every ``control_dt`` of *simulated* time, so a late tick (a CPU stall)
        replays the lost time faithfully instead of holding one stick input over it;
        beyond ``max_catch_up_s`` the time is skipped (and counted in ``late_ticks``).
        """
        self.counters.ticks += 1
        self.poll_link()
        if self.watch is not None:
            for ev in self.watch.on_tick(self.now()):
                self._slave_event(ev)
        target = self.now()
        n = int((target - self.t_sim) / self.sim_dt + 1e-9)
        cap = round(self.max_catch_up_s / self.sim_dt)
        if n > cap:
            self.counters.late_ticks += 1
            skipped = n - cap
            if target - self._late_logged > 5.0:
                self._late_logged = target
                log.warning("master loop %.0f ms late (CPU starved?); the virtual drone "
                            "skips that time", skipped * self.sim_dt * 1e3)
            self.t_sim += skipped * self.sim_dt
            self._next_pilot_t = self.t_sim
            n -= skipped
        if self._sticks is None:
            self._decide()
        for _ in range(n):
            if self.t_sim >= self._next_pilot_t - 1e-9:
                self._decide()
            assert self._sticks is not None
            self.drone.step(self._sticks, self.sim_dt)
            self.t_sim += self.sim_dt
        self.counters.sim_steps += n
        pos = self.drone.position
        self.path_length_m += float(np.linalg.norm(pos - self._last_pos))
        self._last_pos = pos
        self._update_error(pos)
        self._hand_off_landing(pos)
        self._send_pending_disarm()
        self.send_reference()
        self._predict_and_record()
        if self.cue is not None:
            ph = self.phantom
            av = self.drone.avoidance
            self.cue.on_tick(self.now(), self.pilot.name, self.error,
                             "ok" if ph is None else ph.report.failsafe, self.link_state,
                             None if av is None else av.nearest_m)

    def _predict_and_record(self) -> None:
        """The predictive display's forecast, then every message of this period."""
        t = self.now()
        ph, link, rec = self.phantom, self.link, self.recording
        every = self.counters.ticks % LINK_STATS_EVERY_TICKS == 0
        pred = None
        if self.display is not None and link is not None:
            now_ns = link.now_ns()
            pred = self.display.update(self.latest_rx, now_ns, ph.xi_v if (
                self.flight_on and ph is not None) else None)
            if pred is not None:
                rec.predicted(self.now(), pred, now_ns)
        records = link.take_vehicle_records() if link is not None else []
        rec.vehicles_heard(records)
        if self.map is not None:
            self.map.tick(t)  # the scans received: one call when there are none
            if rec.sink is not None:
                rec.map_delta(t, self.map.record(t))
        rec.tick(t, self.drone, pilot=self.pilot_name, phase=self.pilot.phase,
                 error=self.error, counted=self.flight_on, drawn=self.drawn_reference(),
                 link=(self.link_snapshot(), self.link_state)
                 if link is not None and every else None)
        if rec.sink is not None and link is not None and every:
            brief = link.delay_brief()
            if brief is not None:  # one link (a fleet: per vehicle, in the summary)
                latest = None if self.display is None else self.display.latest
                rec.delay(self.now(), brief, None if ph is None else ph.report.ref_age_ms,
                          None if latest is None else latest.horizon_s * 1e3)

    def _decide(self) -> None:
        """The pilot's decision at the current simulated time."""
        out = self.pilot.update(self.pilot_context())
        for r in out.requests:
            self.request(r)
        self.setpoint = out.setpoint
        self._sticks = out.sticks if self.coupling is None else self._couple(out.sticks)
        self._next_pilot_t = max(self._next_pilot_t + self.control_dt,
                                 self.t_sim + 0.5 * self.control_dt)

    def _couple(self, sticks: Sticks) -> Sticks:
        """Bilateral coupling (common/control/bilateral.py): beyond ``[bilateral]
        bound_m`` the virtual drone is pulled toward the phantom, the pilot's sticks
        fade; only while the link is up and the slave flies."""
        assert self.coupling is not None
        ph = self.phantom
        active = ph is not None and self.link_up and ph.report.mode is Mode.FLYING
        return self.coupling.sticks(sticks, self.drone.state,
                                    None if ph is None else ph.xi_v,
                                    None if ph is None else ph.xi_dot_v,
                                    self.control_dt, active=active)

    def _hand_off_landing(self, pos: Array) -> None:
        """Hand the landing to the slave at the envelope's floor margin (design §8).

        While flying, the slave keeps its references ``floor_margin_m`` above the floor
        (it never touches the floor unless told to land). So when the pilot's landing
        (:attr:`master.pilots.Pilot.landing`) takes the virtual drone down through that
        height, the master sends LAND: the
        real drone touches down by itself from there, as the virtual one does, and the
        flight — and its error statistics — end at the hand-off.
        """
        if (self.link is None or self.landing_handed_off or not self.flight_on
                or not self.pilot.landing or self.handoff_height_m <= 0.0):
            return
        descending = self.drone.x[4] < -0.05
        if descending and pos[1] - self.drone.workspace.lo[1] <= self.handoff_height_m:
            self.request("land")
            self.landing_handed_off = True
            self.events.append((self.now(), "landing_handed_off"))
            self._end_flight()

    def _send_pending_disarm(self) -> None:
        """Send a disarm held back by :meth:`request` once the slave is down."""
        if self.disarm_pending and self._reported_mode() in DOWN_MODES:
            self.disarm_pending = False
            self.commands.push(LINK_COMMANDS["disarm"])
            self.events.append((self.now(), "disarm"))
            log.info("command disarm (the slave is down)")

    def _update_error(self, pos: Array) -> None:
        ph = self.phantom
        self.error = None if ph is None else pos - ph.xi_v
        if not self.flight_on and not self.landing_handed_off:
            # (after the hand-off the slave reports flying until the LAND reaches it, and
            # the virtual drone is still above the window's start: the window stays shut)
            started = pos[1] >= self.cfg.error_after_takeoff_m + self.drone.workspace.lo[1]
            if started and ph is not None and ph.report.mode is Mode.FLYING:
                self.flight_on = True
                self.events.append((self.now(), "flight_on"))
        if self.flight_on and not self.drone.armed:
            self._end_flight()
        if self.flight_on and self.error is not None and self.link_up:
            if self.watch is None:  # a fleet: each vehicle scores its own error
                self.errors.add_vector(self.error)
            elif self.watch.state is None:  # not while silent, nor a restarted slave down
                self.pending_errors.add(self.error)

    def reference(self) -> Reference:
        """The one reference of this period: the next command and what the compensation
        makes of the virtual drone's state."""
        acked = self.phantom.report.command_ack if self.phantom is not None else None
        cmd, counter = self.commands.next(acked)
        now_ns = self.link.now_ns() if self.link is not None else int(self.clock() * 1e9)
        sh = self.compensation.shape(self.drone, self._sticks, now_ns)
        return Reference(tuple(sh.xi), tuple(sh.xi_dot), tuple(sh.q), tuple(sh.q_psi), cmd,
                         counter, pilot=self.pilot.name, control=self.compensation.cfg.mode,
                         F_u=None if sh.F_u is None else tuple(float(v) for v in sh.F_u))

    def send_reference(self) -> None:
        ref = self.reference()
        if self.link is not None:
            try:
                msg = self.link.send(ref, t_s=self.now(), flight_on=self.flight_on)
            except Exception as exc:  # invalid payload: a diverged simulation, never fatal
                log.error("reference not sent: %s", exc)
                return
            if self.display is not None:  # what the predictor rolls the phantom through
                self.display.history.add(msg.header.stamp_ns, ref)
        self.counters.refs_sent += 1

    # -- results --------------------------------------------------------------------
    def facts(self) -> SessionFacts:
        """What the end-of-run summary is made of (the error samples since the last
        report count while the link is up)."""
        if self.link_up:
            self.pending_errors.confirm()
        return SessionFacts(
            now_s=self.now(), transport=self.transport_name, pilot=self.pilot,
            drone=self.drone, counters=self.counters, errors=self.errors,
            path_length_m=self.path_length_m, phantom=self.phantom,
            slave_mode=self.slave_mode, slave_loop_hz=self.slave_loop_hz_reports,
            slave_period_p99=self.slave_period_p99_reports, link=self.link_snapshot(),
            commands_issued=[c for _, c in self.commands.issued],
            compensation=self.compensation.summary(),
            slave_watch=None if self.watch is None else self.watch.summary(),
            command_results=self.results.summary(),
            occupancy_map=None if self.map is None else self.map.summary())

    def summary(self, duration_s: float | None = None) -> dict[str, Any]:
        """The end-of-run summary (:func:`master.record.summary.session_summary`)."""
        return session_summary(self.facts(), duration_s)

    def record_events(self) -> None:
        """Write the session's events to the flight record (once, at the end)."""
        self.recording.events(self.events)
