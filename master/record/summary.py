"""The master's end-of-run summary, built from the facts a session hands it.

:func:`session_summary` is what ``python -m master --summary FILE`` writes (plus the
loop timing, the page's numbers and a fleet's per-vehicle block, which
:mod:`master.report` adds): counts of references and reports, the position-error
statistics of the flight (RMS and max of e = ξ_v − ξ_r,v, V frame), the virtual drone's
path and limits, the slave's loop rate and period error as it reported them (median of
the last :data:`SLAVE_TIMING_REPORTS` reports), the link statistics of the master's
endpoint (:mod:`common.link.stats`) and the predictive compensation's figures
(:mod:`master.delay_compensation`). The tests and the docs read these keys by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from common.models.state import POS
from common.rounding import rounded
from common.stats import RollingWindow
from master.state import Counters, ErrorStats, Phantom

if TYPE_CHECKING:
    from master.pilots.pilot import Pilot
    from master.virtual_drone import VirtualDrone

SLAVE_TIMING_REPORTS = 200
"""The slave's loop rate and period error are the median of this many latest reports."""


@dataclass(frozen=True)
class SessionFacts:
    """What a session's summary is made of, at the end of the run."""

    now_s: float                 # the session time so far
    transport: str
    pilot: Pilot
    drone: VirtualDrone
    counters: Counters
    errors: ErrorStats
    path_length_m: float
    phantom: Phantom | None
    slave_mode: str
    slave_loop_hz: RollingWindow
    slave_period_p99: RollingWindow
    link: dict[str, Any]         # the link statistics ({} without a link)
    commands_issued: list[str]
    compensation: dict[str, Any]
    slave_watch: dict[str, int] | None = None  # silences and restarts (one link only)
    command_results: dict[str, Any] | None = None  # what the slave made of each command
    occupancy_map: dict[str, Any] | None = None  # the map built from the scans (master/map.py)


def scan_rates(snap: dict[str, Any], t_all: float) -> dict[str, Any]:
    """The scans down the link (wire v4) beside ``bytes_per_s_down``: their bytes per
    second, the down-link's without them, and what became of the chunks and scans."""
    scan = snap.get("scan") or {}
    sb = int(scan.get("bytes_received", 0))
    per_s = (lambda b: round(b / t_all, 1) if t_all > 0 else None)  # noqa: E731
    return {
        "scan_bytes_per_s": per_s(sb),
        "bytes_per_s_down_without_scans": per_s(snap.get("bytes_received", 0) - sb),
        "scans": {k: scan.get(k, 0) for k in (
            "chunks_received", "chunks_rejected", "chunks", "scans_complete",
            "scans_partial", "scans_dropped", "beams")},
    }


def session_summary(s: SessionFacts, duration_s: float | None = None) -> dict[str, Any]:
    """The summary of the facts ``s``; ``duration_s`` overrides the flight duration
    (default: the session time so far)."""
    dur = s.now_s if duration_s is None else duration_s
    t_all = s.now_s  # byte rates over the whole session (refs flow before link-up)
    snap = s.link
    ph = s.phantom
    slave_rej = ph.report.refs_rejected if ph is not None else 0
    drone = s.drone
    loop_hz, p99 = s.slave_loop_hz, s.slave_period_p99
    out: dict[str, Any] = {
        "duration_s": round(dur, 3),
        "transport": s.transport,
        "pilot": s.pilot.name,
        "refs_sent": s.counters.refs_sent,
        "states_received": s.counters.states_received,
        "datagrams_rejected": int(snap.get("rejected", 0)) + int(slave_rej),
        "datagrams_rejected_master": int(snap.get("rejected", 0)),
        "datagrams_rejected_slave": int(slave_rej),
        "rejected_by_reason": snap.get("rejected_by_reason", {}),
        "rms_position_error_m": rounded(s.errors.rms),
        "max_position_error_m": rounded(s.errors.max if s.errors.n else None),
        "rms_position_error_axis_m": s.errors.rms_axis(),
        "error_samples": s.errors.n,
        "virtual_path_length_m": round(s.path_length_m, 3),
        "final_virtual_position_m": [round(float(v), 4) for v in drone.x[POS]],
        "virtual_time_at_limits_s": {k: round(v, 3) for k, v in
                                     drone.time_at_limits_s.items()},
        "virtual_max_speed_xy_m_s": round(drone.max_speed_xy_m_s, 3),
        "virtual_box_clamps": drone.box_clamps,
        "virtual_avoidance": (None if drone.avoidance is None
                              else drone.avoidance.summary()),
        "slave_loop_hz": rounded(float(np.median(loop_hz.values())) if loop_hz else None),
        "slave_period_error_p99_ms": rounded(float(np.median(p99.values())) if p99 else None),
        "link_rtt_ms_p50": rounded(snap.get("rtt_ms_p50")),
        "link_rtt_ms_p99": rounded(snap.get("rtt_ms_p99")),
        "bytes_per_s_up": round(snap.get("bytes_sent", 0) / t_all, 1) if t_all > 0 else None,
        "bytes_per_s_down": (round(snap.get("bytes_received", 0) / t_all, 1)
                             if t_all > 0 else None),
        **scan_rates(snap, t_all),
        "map": s.occupancy_map,
        "session_s": round(t_all, 3),
        "failsafe_events": s.counters.failsafe_events,
        "failsafe_kinds": s.counters.failsafe_kinds,
        "link_lost_down": snap.get("lost"),
        "link_loss_ratio_down": rounded(snap.get("loss_ratio")),
        "link_reordered_down": snap.get("reordered"),
        "link_duplicates_down": snap.get("duplicates"),
        "link_one_way_ms_p50": rounded(snap.get("one_way_ms_p50")),
        "link_one_way_ms_p99": rounded(snap.get("one_way_ms_p99")),
        "link_jitter_ms": rounded(snap.get("jitter_ms")),
        "refs_accepted_by_slave": ph.report.refs_accepted if ph is not None else 0,
        "slave_overruns": ph.report.overruns if ph is not None else None,
        "slave_final_mode": s.slave_mode,
        "slave_modes_seen": s.counters.slave_modes,
        "commands_issued": s.commands_issued,
        **(s.command_results or {"command_results": [], "commands_refused": {}}),
        "mission_done": bool(s.pilot.done),
        "pilot_rearms": s.pilot.rearms,
        **({} if s.slave_watch is None else {
            "slave_silences": s.slave_watch["silences"],
            "slave_restarts": s.slave_watch["restarts"]}),
        **({} if s.pilot.pad is None else {"joystick": {
            "pad": s.pilot.pad, "losses": s.pilot.pad_losses,
            "returns": s.pilot.pad_returns}}),
        "sim_steps": s.counters.sim_steps,
        "sim_steps_per_s": round(s.counters.sim_steps / t_all, 1) if t_all > 0 else None,
        "late_ticks": s.counters.late_ticks,
        "authenticated": snap.get("authenticated"),
    }
    out.update(s.compensation)
    return out
