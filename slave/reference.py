"""What the controller is asked to track in each mode: pure reference shaping.

The master's references live in the virtual frame V (y up); the controller of (3.13)–
(3.16) maps them to R (z up) with q_r←v. In flying the vehicle tracks them as they
come. The other airborne modes make their own references in R:

* takeoff: a point that moves from where the vehicle was at entry toward the take-off
  target — the mapped virtual position, raised to at least ``takeoff_altitude_m`` above
  the ground — with the target's own velocity plus a closing speed of at most
  ``takeoff_speed_m_s`` (a rate limiter on the gap), so a far or jumping target never
  asks for a step and a moving one (the virtual drone climbing away faster than the
  closing speed) is still caught. The vehicle is *at target* once the point has reached
  the target and the vehicle is within ``capture_radius_m`` of it.
* hold: the position captured at entry, zero velocity, the yaw held at entry.
* landing: the position captured at entry, descending at ``landing_speed_m_s`` to a
  little below the ground (so the vehicle really touches down), yaw held.

:class:`RefR` is one such reference in R; every mode's reference goes to the controller
in R as it is (:meth:`slave.plant.Vehicle.step` →
:meth:`common.sim.emulated_drone.EmulatedDrone.set_reference_r`). :func:`to_virtual` is
the inverse of :func:`map_reference`, to check it.
:func:`guarded` passes one through the slave's own box (:mod:`common.control.box_guard`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.control.box_guard import BoxGuard, guard_reference
from common.link import Mode, Reference
from common.maths.frames import UP_R, attitude_r_to_v, references_v_to_r, vector_r_to_v
from common.maths.quaternion import IDENTITY, Array, canonical, twist_about
from slave.modes import ModeConfig, ModeState

#: How far below the ground the landing reference goes (m), so touchdown is certain.
LANDING_UNDERSHOOT_M = 0.2


@dataclass(frozen=True)
class RefR:
    """Position, velocity and yaw quaternion references in the real frame R."""

    xi: Array
    xi_dot: Array
    q_psi: Array


def map_reference(ref: Reference) -> RefR:
    """The master's virtual references mapped to R (3.11)–(3.12)
    (:func:`common.maths.frames.references_v_to_r`)."""
    return RefR(*references_v_to_r(ref.xi_v, ref.xi_dot_v, ref.q_vpsi))


def guarded(guard: BoxGuard, r: RefR) -> tuple[RefR, int]:
    """``r`` kept in the slave's box with braking and speed limits, and the
    ``GUARD_*`` flags of what was changed; ``r`` itself when nothing was."""
    xi, xi_dot, flags = guard_reference(guard, r.xi, r.xi_dot)
    f = int(flags)
    return (r if f == 0 else RefR(xi, xi_dot, r.q_psi)), f


def to_virtual(r: RefR) -> tuple[Array, Array, Array]:
    """(ξ_v, ξ̇_v, q_v) whose mapping to R is ``r`` (q_v a pure yaw about y_v)."""
    return vector_r_to_v(r.xi), vector_r_to_v(r.xi_dot), attitude_r_to_v(r.q_psi)


def yaw_of(q_r: ArrayLike) -> Array:
    """The yaw (twist about z_r) of an attitude in R, q0 ≥ 0."""
    return canonical(twist_about(np.asarray(q_r, float), UP_R))


def rate_limit(point: ArrayLike, target: ArrayLike, max_step: float) -> Array:
    """Move ``point`` toward ``target`` by at most ``max_step`` (Euclidean)."""
    p, t = np.asarray(point, float), np.asarray(target, float)
    d = t - p
    dist = float(np.linalg.norm(d))
    if dist <= max_step:
        return t.copy()
    return p + d * (max_step / dist)


def takeoff_target(cfg: ModeConfig, virtual: RefR | None, anchor: ArrayLike) -> Array:
    """Where take-off heads: the mapped virtual position, at least take-off altitude up."""
    base = np.asarray(anchor, float) if virtual is None else virtual.xi
    out = base.copy()
    out[2] = max(out[2], cfg.ground_z_m + cfg.takeoff_altitude_m)
    return out


def takeoff_target_velocity(cfg: ModeConfig, virtual: RefR | None) -> Array:
    """Velocity of :func:`takeoff_target`: the virtual velocity, without its vertical
    part while the altitude floor holds the target up."""
    if virtual is None:
        return np.zeros(3)
    vel = np.array(virtual.xi_dot, dtype=float)
    if virtual.xi[2] < cfg.ground_z_m + cfg.takeoff_altitude_m:
        vel[2] = 0.0
    return vel


class ReferenceShaper:
    """Per-mode references; the only memory is the take-off point and held yaw."""

    def __init__(self, cfg: ModeConfig) -> None:
        self.cfg = cfg
        self._entered: tuple[Mode, float] | None = None
        self._point: Array | None = None
        self._yaw: Array = IDENTITY.copy()
        self.target: Array | None = None

    def update(self, ms: ModeState, virtual: RefR | None, position: ArrayLike, t_s: float,
               dt_s: float) -> RefR | None:
        """The reference for this step, or None when the controller is not flying."""
        cfg, mode = self.cfg, ms.mode
        entry = (mode, ms.entered_s)
        just_entered = entry != self._entered
        self._entered = entry
        anchor = np.asarray(ms.anchor_r if ms.anchor_r is not None else position, float)
        zero = np.zeros(3)
        self.target = None
        if mode is Mode.FLYING and virtual is not None:
            self._yaw = virtual.q_psi
            return virtual
        if mode is Mode.TAKEOFF:
            if just_entered or self._point is None:
                self._point = anchor.copy()
            target = takeoff_target(cfg, virtual, anchor)
            carried = self._point + takeoff_target_velocity(cfg, virtual) * dt_s
            new = rate_limit(carried, target, cfg.takeoff_speed_m_s * dt_s)
            vel = (new - self._point) / dt_s if dt_s > 0 else zero
            self._point = new
            self.target = target
            if virtual is not None:
                self._yaw = virtual.q_psi
            return RefR(new, vel, self._yaw)
        if mode in (Mode.HOLD, Mode.FLYING):  # flying without a reference yet: hold
            return RefR(anchor, zero, self._yaw)
        if mode is Mode.LANDING:
            floor = cfg.ground_z_m - LANDING_UNDERSHOOT_M
            z = anchor[2] - cfg.landing_speed_m_s * max(0.0, t_s - ms.entered_s)
            xi = anchor.copy()
            vel = zero.copy()
            if z > floor:
                xi[2], vel[2] = z, -cfg.landing_speed_m_s
            else:
                xi[2] = floor
            return RefR(xi, vel, self._yaw)
        self._point = None
        return None

    def at_target(self, position: ArrayLike) -> bool:
        """In take-off: the moving point reached the target and the vehicle is close."""
        if self.target is None or self._point is None:
            return False
        reached = bool(np.allclose(self._point, self.target, atol=1e-9))
        near = float(np.linalg.norm(np.asarray(position, float) - self.target))
        return reached and near < self.cfg.capture_radius_m
