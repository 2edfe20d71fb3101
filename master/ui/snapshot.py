"""What the master shows on the operator page, and what the page asks of the master.

Two small immutable value types form the whole contract between the master loop and
the web page (thesis Fig. 3.5):

* :class:`UiSnapshot` — one picture of the teleoperation system at time ``t_s``: the
  virtual drone (V frame), the phantom (the real drone's reported state already mapped
  back into V with q_r←v*, (3.11)–(3.12)), the position error e = ξ_v − ξ_r,v, the
  link and slave status, and the predicted phantom (the real drone now, design §9).
  The master *pushes* snapshots with
  :meth:`master.ui.OperatorUI.publish`; the page keeps only the newest one.
* :class:`Command` — an operator request coming from the page (a button, a hotkey,
  the pilot dropdown, the record switch, a click on the floor). The master *receives*
  them through the ``on_command`` callback given to :class:`master.ui.OperatorUI`.

All positions are in the virtual frame V (metres, y up, gravity (0, −g, 0)); all
quaternions are scalar first (Hamilton), like viser's ``wxyz``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import IDENTITY, Array

LinkState = Literal["up", "down", "waiting", "training"]
LINK_STATES: tuple[str, ...] = ("up", "down", "waiting", "training")
"""``training``: no link at all, the virtual drone flies alone (``master --training``)."""

CommandName = Literal["arm", "disarm", "takeoff", "land", "hold", "resume", "pilot", "record",
                      "goto"]
COMMAND_NAMES: tuple[str, ...] = ("arm", "disarm", "takeoff", "land", "hold", "resume", "pilot",
                                  "record", "goto")

PILOT_SOURCES: dict[str, str] = {
    "joystick": "Joystick",
    "square": "Scripted square",
    "hover": "Hover",
    "click": "Click-to-fly",
}
"""Pilot names the page offers (key, sent in ``Command("pilot", pilot=key)``) and the
label shown in the dropdown. A snapshot may report any other name; it is shown as is."""


def _vec(a: ArrayLike, n: int, what: str) -> Array:
    v = np.array(a, dtype=np.float64)
    if v.shape != (n,):
        v = v.reshape(-1)
    if v.shape != (n,):
        raise ValueError(f"{what} must have {n} components, got shape {v.shape}")
    v.setflags(write=False)
    return v


def _quat(a: ArrayLike, what: str) -> Array:
    q = np.array(a, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"{what} must be a quaternion (w, x, y, z), got shape {q.shape}")
    n = math.sqrt(float(q @ q))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"{what} must be a non-zero finite quaternion, got {q.tolist()}")
    q = q / n
    q.setflags(write=False)
    return q


@dataclass(frozen=True)
class LinkStatus:
    """Health of the master↔slave link as the master measures it (design §6)."""

    state: LinkState = "waiting"
    rtt_ms: float | None = None
    loss: float | None = None
    """Fraction of packets lost over the master's measurement window, 0…1."""
    delay_ms: float | None = None
    """One-way delay estimate (e.g. RTT/2 or a clock-synchronised measure)."""
    ref_age_ms: float | None = None
    """Age of the reference the slave is tracking, as the slave reports it."""
    one_way_up_ms: float | None = None
    """One-way delay master → slave (recent median, master's clock; design §9)."""
    one_way_down_ms: float | None = None
    """One-way delay slave → master (recent median)."""
    clock_offset_ms: float | None = None
    """The slave's clock minus the master's, as estimated (0 for a shared clock)."""
    playout_ms: float | None = None
    """The master's playout delay H (down-link), None while its buffer is off."""
    late_fraction: float | None = None
    """Fraction of state reports that arrived after their playout time."""
    horizon_ms: float | None = None
    """How far ahead the predicted phantom looks (down-link delay + wait)."""
    playout_up: str | None = None
    """What plays the references at the slave (wire v5): "off", "buffer", "timeline"."""
    playout_up_ms: float | None = None
    """The H the slave applies (None while its playout is off)."""
    late_up: float | None = None
    """Fraction of references that reached the slave after their playout time."""
    extrapolated_up: float | None = None
    """Fraction of the slave's control steps past its newest reference (timeline)."""

    def __post_init__(self) -> None:
        if self.state not in LINK_STATES:
            raise ValueError(f"link state must be one of {LINK_STATES}, got {self.state!r}")

    @classmethod
    def from_mapping(cls, d: Mapping[str, object]) -> LinkStatus:
        """Accept the plain dict form ``{"state": "up", "rtt_ms": 12.0, "loss": 0.01,
        "delay_ms": 6.0, "ref_age_ms": 8.0}`` (missing keys are unknown)."""

        def num(key: str) -> float | None:
            v = d.get(key)
            if v is None:
                return None
            if not isinstance(v, (int, float, str)):
                raise TypeError(f"link status {key} must be a number, got {v!r}")
            return float(v)

        # type: ignore: the state is any str here; __post_init__ checks it is a LinkState
        return cls(str(d.get("state", "waiting")), num("rtt_ms"), num("loss"),  # type: ignore[arg-type]
                   num("delay_ms"), num("ref_age_ms"), num("one_way_up_ms"),
                   num("one_way_down_ms"), num("clock_offset_ms"), num("playout_ms"),
                   num("late_fraction"), num("horizon_ms"))


@dataclass(frozen=True)
class VehicleView:
    """One vehicle of a fleet (``master.fleet``): its own phantom and status."""

    id: str
    state: str = "waiting"
    """Link state of this vehicle: "up", "lost" (no report for the link timeout) or
    "waiting" (never heard)."""
    mode: str = "unknown"
    failsafe: str = "none"
    position: Array | None = None
    """Its real position mapped into V (not offset-corrected), m."""
    attitude: Array | None = None
    error_m: float | None = None
    """‖ξ_v + d_v − ξ_r,v‖: distance from its formation slot, m."""
    leader: bool = False

    def __post_init__(self) -> None:
        if self.position is not None:
            object.__setattr__(self, "position", _vec(self.position, 3, "position"))
        if self.attitude is not None:
            object.__setattr__(self, "attitude", _quat(self.attitude, "attitude"))


@dataclass(frozen=True)
class UiSnapshot:
    """The state shown on the page at one instant (V frame, SI units).

    Arrays are copied and frozen on construction, so the master may reuse its
    buffers after :meth:`~master.ui.OperatorUI.publish` returns.
    """

    t_s: float
    """Master time of the snapshot, seconds (any monotonic origin)."""
    virtual_position: Array
    """ξ_v, m (V frame)."""
    virtual_attitude: Array = field(default_factory=lambda: IDENTITY.copy())
    """q_v, scalar first (body +y = thrust axis)."""
    rotor_speeds: Array = field(default_factory=lambda: np.zeros(4))
    """Commanded speeds ω_1…ω_4 of the virtual rotors, rad/s."""
    thrust_n: float = 0.0
    """Total commanded thrust of the virtual drone, N."""
    phantom_position: Array | None = None
    """Real drone position mapped into V (q_r←v* ⊗ ξ_r ⊗ q_r←v); None before the first
    state report."""
    phantom_attitude: Array | None = None
    """Real drone attitude mapped into V (q_r←v* ⊗ q_r ⊗ q_r←v); None = unknown."""
    position_error: Array | None = None
    """e = ξ_v − ξ_r,v in V, m. None → computed from the two positions when both exist."""
    link: LinkStatus = field(default_factory=LinkStatus)
    slave_mode: str = "unknown"
    failsafe: str = "none"
    pilot: str = "hover"
    recording: str | None = None
    """Path of the log being written, or None when not recording."""
    reference_path: Array | None = None
    """Optional (N, 3) polyline in V drawn in the scene and top views (e.g. the square)."""
    target: Array | None = None
    """Optional click-to-fly target (x, y, z) in V that the autopilot is flying to."""
    fleet: tuple[VehicleView, ...] = ()
    """With a fleet: one view per vehicle (one phantom each, status rows)."""
    hint: str | None = None
    """What the operator can do next (e.g. after the scripted mission), or None."""
    pad: str | None = None
    """The joystick pilot's pad: "connected", "lost" or "none"; None for other pilots."""
    command_notice: str | None = None
    #: the virtual drone's distance (m, surface to surface) to the nearest obstacle the
    #: master knows (its map, the [workspace] obstacles); None: none known
    obstacle_m: float | None = None
    avoiding: bool = False  # the master's avoidance bounded the sticks this tick
    """A command the real drone refused or aborted, said for a few seconds
    (master.command_results): ``disarm refused: flying (…)``; None otherwise."""
    predicted_position: Array | None = None
    """The predicted phantom: the real drone *now*, forecast from the latest report
    (master.prediction, design §9), V frame; None when there is no forecast."""
    predicted_attitude: Array | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "t_s", float(self.t_s))
        put(self, "virtual_position", _vec(self.virtual_position, 3, "virtual_position"))
        put(self, "virtual_attitude", _quat(self.virtual_attitude, "virtual_attitude"))
        put(self, "rotor_speeds", _vec(self.rotor_speeds, 4, "rotor_speeds"))
        put(self, "thrust_n", float(self.thrust_n))
        if self.phantom_position is not None:
            put(self, "phantom_position", _vec(self.phantom_position, 3, "phantom_position"))
        if self.phantom_attitude is not None:
            put(self, "phantom_attitude", _quat(self.phantom_attitude, "phantom_attitude"))
        if self.position_error is not None:
            put(self, "position_error", _vec(self.position_error, 3, "position_error"))
        elif self.phantom_position is not None:
            e = self.virtual_position - self.phantom_position
            e.setflags(write=False)
            put(self, "position_error", e)
        if isinstance(self.link, Mapping):
            put(self, "link", LinkStatus.from_mapping(self.link))
        if self.reference_path is not None:
            p = np.array(self.reference_path, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
                raise ValueError(f"reference_path must have shape (N>=2, 3), got {p.shape}")
            p.setflags(write=False)
            put(self, "reference_path", p)
        if self.target is not None:
            put(self, "target", _vec(self.target, 3, "target"))
        put(self, "fleet", tuple(v if isinstance(v, VehicleView) else VehicleView(**v)
                                 for v in self.fleet))
        if self.predicted_position is not None:
            put(self, "predicted_position",
                _vec(self.predicted_position, 3, "predicted_position"))
        if self.predicted_attitude is not None:
            put(self, "predicted_attitude", _quat(self.predicted_attitude, "predicted_attitude"))

    @property
    def error_norm(self) -> float | None:
        """‖e‖, m, or None while there is no phantom."""
        return None if self.position_error is None else float(np.linalg.norm(self.position_error))

    @property
    def predicted_error_norm(self) -> float | None:
        """‖ξ_v − ξ_pred‖: the error against the predicted phantom, m (None without one)."""
        if self.predicted_position is None:
            return None
        return float(np.linalg.norm(self.virtual_position - self.predicted_position))


@dataclass(frozen=True)
class Command:
    """An operator request from the page.

    ========== ======================================================================
    name       arguments
    ========== ======================================================================
    arm        —
    disarm     —
    takeoff    —
    land       —
    hold       — (hold the current position)
    resume     — (leave hold, give the sticks back to the pilot)
    pilot      ``pilot``: one of :data:`PILOT_SOURCES` (``"joystick"``, ``"square"``,
               ``"hover"``, ``"click"``)
    record     ``on``: True to start recording, False to stop
    goto       ``target_xz``: (x, z) on the floor of V, m; ``altitude_m``: y, m
    ========== ======================================================================

    ``source`` says where it came from ("button", "hotkey", "dropdown", "checkbox",
    "click", "api"); ``client_id`` is the viser client (browser tab), if any.
    ``vehicle``: with a fleet, the one vehicle a flight command is for (None: all).
    """

    name: CommandName
    pilot: str | None = None
    on: bool | None = None
    target_xz: tuple[float, float] | None = None
    altitude_m: float | None = None
    source: str = "api"
    client_id: int | None = None
    vehicle: str | None = None

    def __post_init__(self) -> None:
        if self.name not in COMMAND_NAMES:
            raise ValueError(f"unknown command {self.name!r}; expected one of {COMMAND_NAMES}")
        if self.name == "pilot" and not self.pilot:
            raise ValueError("Command('pilot') needs pilot=<name>")
        if self.name == "record" and self.on is None:
            raise ValueError("Command('record') needs on=True/False")
        if self.name == "goto":
            if self.target_xz is None or self.altitude_m is None:
                raise ValueError("Command('goto') needs target_xz=(x, z) and altitude_m")
            x, z = (float(c) for c in self.target_xz)
            if not (math.isfinite(x) and math.isfinite(z) and math.isfinite(self.altitude_m)):
                raise ValueError("Command('goto') needs finite coordinates")
            object.__setattr__(self, "target_xz", (x, z))
            object.__setattr__(self, "altitude_m", float(self.altitude_m))

    @property
    def target_v(self) -> Array | None:
        """The goto target as a V point (x, altitude, z), or None."""
        if self.target_xz is None or self.altitude_m is None:
            return None
        return np.array([self.target_xz[0], self.altitude_m, self.target_xz[1]])
