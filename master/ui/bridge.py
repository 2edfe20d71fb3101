"""Between the master session and the operator page (``master.ui``, Viser).

With a fleet (``master.fleet``) the snapshot carries one view per vehicle (its phantom,
link state, mode, failsafe) and a page command with ``vehicle`` set goes to that vehicle
only.

:class:`UiBridge` builds a :class:`master.ui.UiSnapshot` from the session (virtual drone,
phantom mapped into V, error, link status, slave mode) and turns the page's
:class:`master.ui.Command` objects into session actions (arm, disarm, take off, land,
hold, resume, pilot switch, record on/off, click-to-fly goto). It uses only the
session's public interface: its state (drone, phantom, error, link and slave state), the
operator entry points (:meth:`~master.session.MasterSession.operator`,
:meth:`~master.session.MasterSession.operator_for_vehicle`), what the page draws
(:meth:`~master.session.MasterSession.drawn_reference`) and the recording switch
(:meth:`~master.session.MasterSession.start_recording` / ``stop_recording``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from common.config import ConfigFile
from common.control.workspace import Workspace
from common.link import StateReport
from master.command_results import CommandOutcome
from master.session import MasterSession
from master.ui.guidance import next_step

if TYPE_CHECKING:
    from master.record.recorder import FlightRecorder
    from master.record.tap import Sink
    from master.ui import UiSnapshot

log = logging.getLogger(__name__)


def _notice(out: CommandOutcome | None) -> str | None:
    if out is None:
        return None
    return f"{'The master' if out.by == 'master' else 'The real drone'}: {out.sentence()}."


def _recording_name(sink: Sink | None) -> str | None:
    """What the page shows for the session's recording: None when not recording, a flight
    recorder's file, "" for any other sink."""
    if sink is None:
        return None
    from master.record.recorder import FlightRecorder  # mcap: loaded once something records

    return str(sink.path) if isinstance(sink, FlightRecorder) else ""


class UiBridge:
    def __init__(self, cf: ConfigFile, session: MasterSession) -> None:
        from master.ui import CommandQueue, OperatorUI, UiConfig

        self.session = session
        self.cf = cf
        self.queue = CommandQueue()
        from master.ui.config import flight_controller_label

        ucfg = replace(UiConfig.from_section(cf.section("ui", required=False)),
                       flight_controller=flight_controller_label(cf))
        self.ui = OperatorUI(ucfg, Workspace.from_section(cf.section("workspace")), self.queue)
        self.url = ""
        self._owned_recorder: FlightRecorder | None = None
        self.last: UiSnapshot | None = None

    def start(self) -> str:
        self.url = self.ui.start()
        return self.url

    def stop(self) -> None:
        self.ui.stop()
        if self._owned_recorder is not None:
            self.session.stop_recording()
            self._owned_recorder.close()
            self._owned_recorder = None

    def drain(self) -> None:
        s = self.session
        for cmd in self.queue.drain():
            if cmd.name == "record":
                self._record(bool(cmd.on))
            elif cmd.name == "goto":
                s.operator("goto", target=cmd.target_v)
            elif cmd.name == "pilot":
                s.operator("pilot", pilot=cmd.pilot)
            elif not (cmd.vehicle and s.operator_for_vehicle(cmd.vehicle, cmd.name)):
                s.operator(cmd.name)  # for the one vehicle (or every one of a fleet)

    def _record(self, on: bool) -> None:
        s = self.session
        if on and s.recorder is None:
            from master.record.recorder import FlightRecorder

            path = Path(s.cfg.log_dir) / time.strftime("flight-%Y%m%d-%H%M%S.mcap")
            recorder = FlightRecorder(path)
            self._owned_recorder = recorder
            s.start_recording(recorder)
            log.info("recording to %s", path)
        elif not on and self._owned_recorder is not None:
            s.stop_recording()
            self._owned_recorder.close()
            self._owned_recorder = None

    def publish(self) -> None:
        from master.ui import LinkStatus, UiSnapshot

        s = self.session
        d = s.drone
        ph = s.phantom
        snap = s.link_snapshot()
        delay = s.delay_brief()
        pred = s.prediction
        path, target = s.drawn_reference()
        fleet = s.fleet_views()  # a fleet: one per vehicle
        # a fleet: one phantom per vehicle instead of the offset-corrected leader
        shown = None if fleet else ph
        snapshot = UiSnapshot(
            t_s=s.now(),
            virtual_position=d.position,
            virtual_attitude=d.attitude,
            rotor_speeds=d.rotor_speeds(),
            thrust_n=d.thrust_N,
            phantom_position=None if shown is None else shown.xi_v,
            phantom_attitude=None if shown is None else shown.q_v,
            position_error=s.error,
            link=LinkStatus(s.link_state, snap.get("rtt_ms_p50"), snap.get("loss_ratio"),
                            snap.get("one_way_ms_p50"),
                            None if ph is None else ph.report.ref_age_ms,
                            delay.get("one_way_out_ms"), delay.get("one_way_in_ms"),
                            delay.get("offset_ms"), delay.get("playout_ms"),
                            delay.get("late_fraction"),
                            None if pred is None else 1e3 * pred.horizon_s,
                            *_playout_up(None if ph is None else ph.report)),
            slave_mode=s.slave_mode,
            failsafe="none" if ph is None else ph.report.failsafe,
            pilot=s.pilot_name,
            recording=_recording_name(s.recorder),
            reference_path=path,
            target=target,
            fleet=fleet,
            hint=next_step(s.pilot, d, "ok" if ph is None else ph.report.failsafe,
                           None if s.watch is None else s.watch.state),
            pad=s.pilot.pad,
            command_notice=_notice(s.results.notice(s.now())),
            obstacle_m=None if d.avoidance is None else d.avoidance.nearest_m,
            avoiding=d.avoidance is not None and d.avoidance.acting,
            predicted_position=None if pred is None else pred.xi_v,
            predicted_attitude=None if pred is None else pred.q_v,
        )
        self.last = snapshot
        self.ui.publish(snapshot)
        if s.map is not None:  # at most [map] draw_hz, only what changed
            update = s.map.draw(s.now(), float(d.position[1]))  # its height: V y = R z
            if update is not None:
                self.ui.publish_map(update)

    def stats(self) -> dict[str, float | int]:
        """The page's render numbers (tick rate, work per tick, clients, …)."""
        from dataclasses import asdict

        return asdict(self.ui.stats())


def _playout_up(report: StateReport | None) -> tuple[str | None, float | None, float | None,
                                                      float | None]:
    """The slave's playout as its latest report says it applies it (wire v5)."""
    if report is None:
        return None, None, None, None
    return (report.playout, report.playout_ms, report.late_fraction,
            report.extrapolated_fraction)
