"""Flight recorder: one MCAP file with JSON-encoded messages, one channel per signal.

Channels (topic → what), each with a JSON Schema (``jsonschema`` encoding) so Foxglove
Studio shows the fields and plots them:

* ``/virtual/state`` — the virtual drone in V: position, velocity, attitude (w, x, y, z),
  body rate, thrust, torque, armed, desired roll/pitch/yaw rate of the stick PID;
* ``/real/state`` — the slave's report, raw in R (``position_r``, ``attitude_r``…) and
  mapped into V with q_r←v* (``position_v``, ``attitude_v``…), mode, failsafe;
* ``/pilot/sticks`` — roll, pitch, yaw, thrust sticks, pilot name and phase;
* ``/error/position`` — e = ξ_v − ξ_r,v (x, y, z, norm) and whether it is counted;
* ``/link/stats`` — the master endpoint's link statistics (RTT, loss, jitter…);
* ``/pilot/reference`` — the reference path (scripted square) and the click-to-fly
  target the page draws, written when they change (for the replay);
* ``/real/predicted`` — the predictive display's forecast of the real drone now
  (:mod:`master.prediction`), with its horizon and the up-link delay it used;
* ``/link/delay`` — clock offset, one-way delays (recent medians) both ways, the
  master's playout delay and late fraction, 10 Hz (:mod:`common.link.clock`);
* ``/map/delta`` — the occupancy map built from the slave's scans (:mod:`master.map`):
  a keyframe of every voxel's state, then the voxels that changed, at the map's draw
  rate (:mod:`master.record.map_log`);
* ``/events`` — commands and other discrete events;
* with a fleet, per vehicle ``/fleet/<id>/real/state`` and ``/fleet/<id>/error/position``
  (its phantom, and its error from the virtual drone plus its formation offset).

Log time = master monotonic time (ns since the session start + the file's start stamp).
:func:`read_log` reads a file back into ``{topic: [message dict, …]}`` for the plots.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

log = logging.getLogger(__name__)

_NUM = {"type": "number"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_QUAT = {"type": "array", "items": _NUM, "minItems": 4, "maxItems": 4,
         "description": "quaternion w, x, y, z (Hamilton, scalar first)"}


def _schema(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": {"t_s": _NUM, **props}}


SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/virtual/state": ("quadtele.VirtualState", _schema("virtual drone state in V (y up)", {
        "position": _VEC3, "velocity": _VEC3, "attitude": _QUAT, "body_rate": _VEC3,
        "thrust_N": _NUM, "torque_Nm": _VEC3, "armed": {"type": "boolean"},
        "phi_d": _NUM, "theta_d": _NUM, "yaw_rate_d": _NUM})),
    "/real/state": ("quadtele.RealState", _schema("real drone state, raw R and mapped V", {
        "position_v": _VEC3, "velocity_v": _VEC3, "attitude_v": _QUAT,
        "position_r": _VEC3, "velocity_r": _VEC3, "attitude_r": _QUAT, "body_rate_r": _VEC3,
        "rotor_speeds_rad_s": {"type": "array", "items": _NUM},
        "mode": {"type": "string"}, "failsafe": {"type": "string"},
        "armed": {"type": "boolean"}, "loop_hz": _NUM,
        "ref_age_ms": {"type": ["number", "null"]}})),
    "/pilot/sticks": ("quadtele.Sticks", _schema("pilot sticks in [-1, 1]", {
        "roll": _NUM, "pitch": _NUM, "yaw": _NUM, "thrust": _NUM,
        "pilot": {"type": "string"}, "phase": {"type": "string"}})),
    "/error/position": ("quadtele.PositionError", _schema("e = xi_v - xi_r,v in V", {
        "x": _NUM, "y": _NUM, "z": _NUM, "norm": _NUM, "counted": {"type": "boolean"}})),
    "/link/stats": ("quadtele.LinkStats", _schema("master-side link statistics", {
        "rtt_ms_p50": {"type": ["number", "null"]}, "rtt_ms_p99": {"type": ["number", "null"]},
        "lost": {"type": "integer"}, "rejected": {"type": "integer"},
        "jitter_ms": _NUM, "state": {"type": "string"}})),
    "/pilot/reference": ("quadtele.Reference", _schema("reference path and target drawn", {
        "path": {"type": ["array", "null"], "items": _VEC3},
        "target": {"oneOf": [_VEC3, {"type": "null"}]}})),
    "/real/predicted": ("quadtele.PredictedState", _schema(
        "predicted real drone now (predictive display, design §9), V and R", {
            "position_v": _VEC3, "velocity_v": _VEC3, "attitude_v": _QUAT,
            "position_r": _VEC3, "horizon_ms": _NUM, "up_delay_ms": _NUM,
            "mode": {"type": "string"}, "link_ns": {"type": "integer"}})),
    "/link/delay": ("quadtele.LinkDelay", _schema("clock offset, one-way delays, playout", {
        "offset_ms": {"type": ["number", "null"]}, "skew_ppm": {"type": ["number", "null"]},
        "one_way_down_ms": {"type": ["number", "null"]},
        "one_way_up_ms": {"type": ["number", "null"]},
        "playout_down_ms": {"type": ["number", "null"]},
        "up_delay_ms": {"type": ["number", "null"]},
        "late_fraction_down": _NUM, "horizon_ms": {"type": ["number", "null"]},
        "link_ns": {"type": "integer"}})),
    "/map/delta": ("quadtele.MapDelta", _schema(
        "occupancy map in R: keyframe (every voxel's state) or the voxels that changed", {
            "kind": {"enum": ["key", "delta"]},
            "lo_r": _VEC3, "resolution_m": _NUM,
            "shape": {"type": "array", "items": {"type": "integer"}},
            "floor_z_m": _NUM, "ceiling_z_m": _NUM,
            "states": {"type": "string", "description":
                       "base64 zlib uint8 per voxel, 0 unknown 1 free 2 occupied, x-y-z order"},
            "occupied": {"type": "string", "description": "base64 zlib int32 voxel indices"},
            "free": {"type": "string", "description": "base64 zlib int32 voxel indices"}})),
    "/events": ("quadtele.Event", _schema("discrete event", {
        "event": {"type": "string"}, "detail": {"type": "string"}})),
}


UNTHROTTLED = ("/events", "/pilot/reference", "/map/delta")
"""Channels written on change, never dropped by the rate limit."""


def _clean(v: Any) -> Any:
    """JSON-safe: numpy scalars to float, NaN/inf to None."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, bool) or v is None or isinstance(v, str | int):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f if f == f and abs(f) != float("inf") else None


class FlightRecorder:
    """Writes messages to an MCAP file; ``write(topic, t_s, dict)``; ``close()`` flushes."""

    def __init__(self, path: str | Path, *, rate_hz: float = 100.0,
                 metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb")
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="quadtele-master")
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._origin_ns = time.time_ns()
        self._min_dt = 1.0 / rate_hz
        self._last: dict[str, float] = {}
        self.messages = 0
        if metadata:
            self._w.add_metadata("session", {k: str(v) for k, v in metadata.items()})
        for topic, (name, schema) in SCHEMAS.items():
            sid = self._w.register_schema(name=name, encoding="jsonschema",
                                          data=json.dumps(schema).encode())
            self._channels[topic] = self._w.register_channel(topic, "json", sid)
            self._seq[topic] = 0
        self.closed = False

    def add_channel(self, topic: str, *, like: str) -> None:
        """Register ``topic`` with the schema of channel ``like`` (e.g. one
        ``/fleet/<vehicle>/real/state`` per vehicle of a fleet, like ``/real/state``)."""
        if self.closed or topic in self._channels:
            return
        name, schema = SCHEMAS[like]
        sid = self._w.register_schema(name=name, encoding="jsonschema",
                                      data=json.dumps(schema).encode())
        self._channels[topic] = self._w.register_channel(topic, "json", sid)
        self._seq[topic] = 0

    def write(self, channel: str, t_s: float, message: dict[str, Any]) -> None:
        if self.closed or channel not in self._channels:
            return
        last = self._last.get(channel)
        if channel not in UNTHROTTLED and last is not None and t_s - last < self._min_dt * 0.999:
            return
        self._last[channel] = t_s
        stamp = self._origin_ns + int(t_s * 1e9)
        data = json.dumps(_clean(message), separators=(",", ":")).encode()
        self._seq[channel] += 1
        self._w.add_message(self._channels[channel], log_time=stamp, data=data,
                            publish_time=stamp, sequence=self._seq[channel])
        self.messages += 1

    def event(self, t_s: float, event: str, detail: str = "") -> None:
        self.write("/events", t_s, {"t_s": t_s, "event": event, "detail": detail})

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._w.finish()
        self._fh.close()
        log.info("flight log %s: %d messages", self.path, self.messages)


def read_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """All messages of a flight log, per topic, in log-time order."""
    out: dict[str, list[dict[str, Any]]] = {}
    with Path(path).open("rb") as fh:
        reader = make_reader(fh)
        for _sch, channel, message in reader.iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out
