"""What the master session writes to the flight recorder, and when: the one writer.

A :class:`RecorderTap` sits between the session and a sink (a
:class:`master.record.recorder.FlightRecorder`, or any object with ``write(channel,
t_s, message)``). Every message of a flight record goes through it: the session hands
it explicit inputs (the report, the virtual drone, the sticks' pilot, the error, the
prediction, the link's figures, a fleet's per-vehicle records, the events) and the tap
builds the messages of the channels listed in :mod:`master.record.recorder`. The sink
can be switched on and off during a flight (the page's *Record* switch) with
:meth:`RecorderTap.attach` and :meth:`RecorderTap.detach`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from common.maths.quaternion import Array
from common.models.state import OMEGA, POS, QUAT, VEL
from master.link import VehicleRecord
from master.state import Phantom

if TYPE_CHECKING:
    from master.prediction import PredictedPhantom
    from master.virtual_drone import VirtualDrone

LINK_STATS_EVERY_TICKS = 10
"""``/link/stats`` and ``/link/delay`` are written every this many ticks (10 Hz at the
100 Hz reference rate)."""


class Sink(Protocol):
    def write(self, channel: str, t_s: float, message: dict[str, Any]) -> None: ...


class ChannelSink(Sink, Protocol):
    """A sink that registers extra channels (a fleet's per-vehicle ones)."""

    def add_channel(self, topic: str, *, like: str) -> None: ...


def real_message(ph: Phantom) -> dict[str, Any]:
    """The ``/real/state`` message: the report raw in R and mapped into V."""
    r = ph.report
    return {"t_s": ph.t_s, "position_v": ph.xi_v.tolist(), "velocity_v": ph.xi_dot_v.tolist(),
            "attitude_v": ph.q_v.tolist(), "position_r": list(r.xi_r),
            "velocity_r": list(r.xi_dot_r), "attitude_r": list(r.q_r),
            "body_rate_r": list(r.omega_r), "rotor_speeds_rad_s": list(r.rotor_speeds_rad_s),
            "mode": r.mode.value, "failsafe": r.failsafe, "armed": r.armed,
            "loop_hz": r.loop_hz, "ref_age_ms": r.ref_age_ms}


def error_message(t_s: float, e: Array, counted: bool) -> dict[str, Any]:
    """The ``/error/position`` message."""
    return {"t_s": t_s, "x": e[0], "y": e[1], "z": e[2], "norm": float(np.linalg.norm(e)),
            "counted": counted}


class RecorderTap:
    """The session's recording: a sink (or none) and what was last written to it."""

    def __init__(self, sink: Sink | None = None, vehicles: tuple[str, ...] = ()) -> None:
        self.sink: Sink | None = None
        self.vehicles = vehicles
        self._drawn: tuple[bytes | None, bytes | None] | None = None
        if sink is not None:
            self.attach(sink)

    def attach(self, sink: Sink) -> None:
        """Record into ``sink`` from now on (the drawn reference is written again; a
        fleet's per-vehicle channels are registered)."""
        self.sink = sink
        self._drawn = None
        if self.vehicles:
            channels: ChannelSink = sink  # type: ignore[assignment]  # a fleet records to MCAP
            for v in self.vehicles:
                channels.add_channel(f"/fleet/{v}/real/state", like="/real/state")
                channels.add_channel(f"/fleet/{v}/error/position", like="/error/position")

    def detach(self) -> Sink | None:
        """Stop recording; returns the sink it wrote to (the caller closes it)."""
        sink, self.sink, self._drawn = self.sink, None, None
        return sink

    def real_state(self, t_s: float, ph: Phantom) -> None:
        """``/real/state`` for one state report."""
        if self.sink is not None:
            self.sink.write("/real/state", t_s, real_message(ph))

    def tick(self, t: float, d: VirtualDrone, *, pilot: str, phase: str,
             error: Array | None, counted: bool,
             drawn: tuple[Array | None, Array | None],
             link: tuple[dict[str, Any], str] | None) -> None:
        """One period's messages: the virtual state, the sticks, the error, the drawn
        reference (on change) and ``link`` (its statistics and state) when given."""
        rec = self.sink
        if rec is None:
            return
        rec.write("/virtual/state", t, {
            "t_s": t, "position": list(d.x[POS]), "velocity": list(d.x[VEL]),
            "attitude": list(d.x[QUAT]), "body_rate": list(d.x[OMEGA]),
            "thrust_N": d.thrust_N, "torque_Nm": list(d.torque_Nm), "armed": d.armed,
            "phi_d": d.phi_d, "theta_d": d.theta_d, "yaw_rate_d": d.yaw_rate_d,
            "limits": d.limits})
        st = d.sticks
        rec.write("/pilot/sticks", t, {"t_s": t, "roll": st.roll, "pitch": st.pitch,
                                       "yaw": st.yaw, "thrust": st.thrust,
                                       "pilot": pilot, "phase": phase})
        if error is not None:
            rec.write("/error/position", t, error_message(t, error, counted))
        # what the page draws besides the vehicles (replay: master/record/replay.py), on change
        path, tgt = drawn
        key = (None if path is None else path.tobytes(), None if tgt is None else tgt.tobytes())
        if key != self._drawn:
            self._drawn = key
            rec.write("/pilot/reference", t, {
                "t_s": t, "path": None if path is None else path.tolist(),
                "target": None if tgt is None else tgt.tolist()})
        if link is not None:
            snap, state = link
            rec.write("/link/stats", t, {"t_s": t, **{k: v for k, v in snap.items()
                                                      if not isinstance(v, dict)},
                                         "state": state})

    def predicted(self, t: float, p: PredictedPhantom, now_ns: int) -> None:
        """``/real/predicted``: the predictive display's forecast of this tick."""
        if self.sink is not None:
            self.sink.write("/real/predicted", t, {
                "t_s": t, "position_v": p.xi_v.tolist(), "velocity_v": p.xi_dot_v.tolist(),
                "attitude_v": p.q_v.tolist(), "position_r": p.xi_r.tolist(),
                "horizon_ms": p.horizon_s * 1e3, "up_delay_ms": p.up_delay_s * 1e3,
                "mode": p.mode, "link_ns": now_ns})

    def delay(self, t: float, b: dict[str, Any], up_delay_ms: float | None,
              horizon_ms: float | None) -> None:
        """``/link/delay``: what the master knows of the clock and the delays."""
        if self.sink is not None:
            self.sink.write("/link/delay", t, {
                "t_s": t, "offset_ms": b["offset_ms"], "skew_ppm": b["skew_ppm"],
                "one_way_down_ms": b["one_way_in_ms"], "one_way_up_ms": b["one_way_out_ms"],
                "playout_down_ms": b["playout_ms"], "late_fraction_down": b["late_fraction"],
                "up_delay_ms": up_delay_ms, "horizon_ms": horizon_ms, "link_ns": b["now_ns"]})

    def map_delta(self, t: float, message: dict[str, Any] | None) -> None:
        """``/map/delta``: the occupancy map's keyframe or changes
        (:mod:`master.record.map_log`), when there is one."""
        if self.sink is not None and message is not None:
            self.sink.write("/map/delta", t, message)

    def vehicles_heard(self, records: Iterable[VehicleRecord]) -> None:
        """A fleet's per-vehicle state reports and counted formation errors."""
        if self.sink is None:
            return
        for r in records:
            if r.phantom is not None:
                self.sink.write(f"/fleet/{r.vehicle}/real/state", r.t_s,
                                real_message(r.phantom))
            if r.error is not None:
                self.sink.write(f"/fleet/{r.vehicle}/error/position", r.t_s,
                                error_message(r.t_s, r.error, True))

    def events(self, events: Iterable[tuple[float, str]]) -> None:
        """``/events``: the session's events (at the end of the run)."""
        if self.sink is not None:
            for t, e in events:
                self.sink.write("/events", t, {"t_s": t, "event": e, "detail": ""})
