"""The flight envelope of the real vehicle (design §8): one small object, both sides.

The real vehicle's limits are the truth. The master's virtual drone limits the pilot
with them (it never asks for more than the real drone can do, and the pilot meets the
limit where it is harmless); the slave bounds the force law (3.13) with them and keeps
its own box whatever the master sends.

Numbers come from ``[vehicle]`` (thrust-to-weight 4 f_max / m g) and ``[envelope]``
(tilt, speeds, accelerations, braking, margins); each default in
``configs/default.toml`` carries its reason. All quantities SI, angles in radians,
speeds and accelerations in the vehicle's world frame (horizontal = the two axes
orthogonal to the up axis).

Derived quantities:

* ``T_max_N = 4 f_max`` (2.1)–(2.4): the most the rotors give;
* ``thrust_usable_N = thrust_fraction · T_max``: what the force law may ask for, the
  rest kept for the attitude torques of (3.15) (the mixer gives roll/pitch priority);
* ``a_xy_feasible_m_s2 = g tan(tilt_max)``: the horizontal acceleration at constant
  altitude at the tilt limit, if the thrust allows it;
* :meth:`braking_speed`: the speed toward a wall from which the real vehicle stops
  within the remaining distance, sqrt(2 a_brake d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.config import Section, derived, param, read_config
from common.models.params import QuadParams


@dataclass(frozen=True)
class Envelope:
    """The real vehicle's flight envelope (design §8).

    Attributes
    ----------
    mass_kg, g
        Vehicle mass and gravity (from ``[vehicle]``).
    T_max_N
        Total rotor thrust limit 4 f_max (from ``[vehicle]``).
    tilt_max_rad
        Largest angle between F_u (the body up axis) and the world up axis.
    thrust_fraction
        Share of ``T_max_N`` the slave's force law may use (vertical priority inside it).
    attitude_rate_max_rad_s
        Largest body rate the attitude loop (3.15) is asked for: its error angle is
        clamped so that ``2 K_pa |ln q_e| / K_da`` stays below this rate.
    speed_max_xy_m_s, speed_max_up_m_s, speed_max_down_m_s
        Horizontal and vertical speed limits of the virtual drone (the reference).
    accel_max_xy_m_s2, accel_max_z_m_s2
        Horizontal and vertical acceleration limits of the virtual drone.
    brake_accel_m_s2
        a_brake: the deceleration the walls are approached with (speed toward a wall
        ≤ sqrt(2 a_brake d)).
    box_margin_m
        The slave clamps references to the workspace box shrunk by this on every side
        wall and the ceiling; the virtual drone brakes for the same shrunk walls.
    floor_margin_m
        While flying, the slave's references stay at least this far above the floor
        (the virtual drone may rest on the floor; the real one does not touch it until
        it is told to land).
    """

    mass_kg: float = derived()
    g: float = derived()
    T_max_N: float = derived()
    tilt_max_rad: float = param(math.radians(35.0), key="tilt_max_deg", gt=0, lt=90,
                                unit="deg")
    thrust_fraction: float = param(0.9, gt=0, le=1)
    attitude_rate_max_rad_s: float = param(math.radians(220.0), key="attitude_rate_max_deg_s",
                                           gt=0, unit="deg")
    speed_max_xy_m_s: float = param(3.0, gt=0)
    speed_max_up_m_s: float = param(1.5, gt=0)
    speed_max_down_m_s: float = param(1.0, gt=0)
    accel_max_xy_m_s2: float = param(4.0, gt=0)
    accel_max_z_m_s2: float = param(3.0, gt=0)
    brake_accel_m_s2: float = param(2.5, gt=0)
    box_margin_m: float = param(0.5, ge=0)
    floor_margin_m: float = param(0.3, ge=0)

    def __post_init__(self) -> None:
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise ValueError(f"tilt_max_rad must be in (0, π/2), got {self.tilt_max_rad}")
        if not self.thrust_usable_N > self.hover_thrust_N:
            raise ValueError(
                f"usable thrust {self.thrust_usable_N:.3f} N (thrust_fraction "
                f"{self.thrust_fraction:g} of T_max {self.T_max_N:.3f} N) must exceed the "
                f"weight m g = {self.hover_thrust_N:.3f} N")
        for name in ("speed_max_xy_m_s", "speed_max_up_m_s", "speed_max_down_m_s",
                     "accel_max_xy_m_s2", "accel_max_z_m_s2", "brake_accel_m_s2",
                     "attitude_rate_max_rad_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.accel_max_xy_m_s2 > self.a_xy_feasible_m_s2:
            raise ValueError(
                f"accel_max_xy_m_s2 {self.accel_max_xy_m_s2:g} is more than the real "
                f"vehicle can do at the tilt limit ({self.a_xy_feasible_m_s2:.2f} m/s²)")

    # -- derived ---------------------------------------------------------------------
    @property
    def hover_thrust_N(self) -> float:
        return self.mass_kg * self.g

    @property
    def thrust_to_weight(self) -> float:
        """4 f_max / m g of the real vehicle (design §8)."""
        return self.T_max_N / self.hover_thrust_N

    @property
    def thrust_usable_N(self) -> float:
        return self.thrust_fraction * self.T_max_N

    @property
    def a_xy_feasible_m_s2(self) -> float:
        """Horizontal acceleration at constant altitude at the tilt limit, thrust allowing:
        min(g tan θ_max, sqrt((T_usable/m)² − g²))."""
        a_thrust = math.sqrt(max((self.thrust_usable_N / self.mass_kg) ** 2 - self.g ** 2,
                                 0.0))
        return min(self.g * math.tan(self.tilt_max_rad), a_thrust)

    def braking_speed(self, distance_m: float) -> float:
        """sqrt(2 a_brake d): the fastest approach to a wall ``distance_m`` away from which
        the vehicle still stops at the wall (0 at or beyond it)."""
        return math.sqrt(2.0 * self.brake_accel_m_s2 * distance_m) if distance_m > 0 else 0.0

    # -- construction ----------------------------------------------------------------
    @classmethod
    def from_section(cls, p: QuadParams, sec: Section) -> Envelope:
        """``[envelope]`` with the vehicle's m, g and 4 f_max (every key optional)."""
        return read_config(cls, sec, mass_kg=p.mass_kg, g=p.g, T_max_N=4.0 * p.rotors.f_max_N)
