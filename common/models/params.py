"""Vehicle parameters as frozen dataclasses, read from the ``[vehicle]`` config section."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigFile, Section, nested, param, read_config
from common.maths.frames import R_R_FROM_V
from common.maths.quaternion import Array

MODEL_NAMES = ("quaternion", "euler_lagrange", "newton_euler")


@dataclass(frozen=True)
class RotorParams:
    """Rotor model (2.1)–(2.2) and mixing geometry (2.59).

    f_i = k_f ω_i², τ_i = k_τ ω_i²; l is the lever arm of (2.59); rotor i spins with
    sign (−1)^{i+1}. Each motor is limited to [0, f_max] and follows its command with
    a first-order lag of time constant ``motor_tau_s`` (0 = ideal).
    """

    arm_length_m: float = param(gt=0, unit="m", doc="lever arm l of (2.59)")
    k_f: float = param(gt=0, doc="thrust coefficient of (2.1)")
    k_tau: float = param(gt=0, doc="drag coefficient of (2.2)")
    f_max_N: float = param(gt=0, unit="N", doc="per-motor thrust limit")
    motor_tau_s: float = param(optional=0.0, ge=0, unit="s", doc="first-order motor lag")

    @property
    def omega_max_rad_s(self) -> float:
        return float(np.sqrt(self.f_max_N / self.k_f))


@dataclass(frozen=True)
class QuadParams:
    """Rigid body (2.56)–(2.58) plus rotors. ``J`` is the body inertia in the real
    (z-up) body frame; :meth:`inertia_in` gives it for the y-up virtual body."""

    name: str = param(optional="vehicle")
    mass_kg: float = param(gt=0, unit="kg")
    J: Array = param(key="J_kg_m2", kind="inertia", unit="kg m²")
    g: float = param(key="g_m_s2", optional=9.81, gt=0, unit="m/s²")
    rotors: RotorParams = nested()
    model: str = param("quaternion", choices=MODEL_NAMES)
    radius_m: float = param(0.26, gt=0, unit="m",
                            doc="the airframe as a sphere: what touches an obstacle")

    def inertia_in(self, up: str) -> Array:
        """J in a body frame whose thrust axis is ``up`` ('z' real, 'y' virtual).

        The virtual body axes map to the real ones through q_r←v (3.10):
        J_v = Rᵀ J_r R with R = R(q_r←v), so J_v = diag(J_yy, J_zz, J_xx) for a diagonal J_r.
        """
        if up == "z":
            return self.J
        if up == "y":
            return R_R_FROM_V.T @ self.J @ R_R_FROM_V
        raise ValueError(f"up axis must be 'y' or 'z', got {up!r}")

    @property
    def hover_thrust_N(self) -> float:
        return self.mass_kg * self.g

    @classmethod
    def from_section(cls, sec: Section) -> QuadParams:
        p = read_config(cls, sec)
        if 4 * p.rotors.f_max_N <= p.hover_thrust_N:
            raise sec.fail(
                "f_max_N",
                f"is too small to hover: 4 x {p.rotors.f_max_N:g} N <= m g = "
                f"{p.hover_thrust_N:.3f} N",
            )
        return p

    @classmethod
    def load(cls, path: str, section: str = "vehicle") -> QuadParams:
        return cls.from_section(ConfigFile.load(path).section(section))
