"""Vehicle parameters as frozen dataclasses, read from the ``[vehicle]`` config section."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigFile, Section
from common.maths.frames import Q_R_FROM_V
from common.maths.quaternion import Array, to_matrix

MODEL_NAMES = ("quaternion", "euler_lagrange", "newton_euler")


@dataclass(frozen=True)
class RotorParams:
    """Rotor model (2.1)–(2.2) and mixing geometry (2.59).

    f_i = k_f ω_i², τ_i = k_τ ω_i²; l is the lever arm of (2.59); rotor i spins with
    sign (−1)^{i+1}. Each motor is limited to [0, f_max] and follows its command with
    a first-order lag of time constant ``motor_tau_s`` (0 = ideal).
    """

    arm_length_m: float
    k_f: float
    k_tau: float
    f_max_N: float
    motor_tau_s: float

    @property
    def omega_max_rad_s(self) -> float:
        return float(np.sqrt(self.f_max_N / self.k_f))


@dataclass(frozen=True)
class QuadParams:
    """Rigid body (2.56)–(2.58) plus rotors. ``J`` is the body inertia in the real
    (z-up) body frame; :meth:`inertia_in` gives it for the y-up virtual body."""

    name: str
    mass_kg: float
    J: Array
    g: float
    rotors: RotorParams
    model: str = "quaternion"

    def inertia_in(self, up: str) -> Array:
        """J in a body frame whose thrust axis is ``up`` ('z' real, 'y' virtual).

        The virtual body axes map to the real ones through q_r←v (3.10):
        J_v = Rᵀ J_r R with R = R(q_r←v), so J_v = diag(J_yy, J_zz, J_xx) for a diagonal J_r.
        """
        if up == "z":
            return self.J
        if up == "y":
            R = to_matrix(Q_R_FROM_V)
            return R.T @ self.J @ R
        raise ValueError(f"up axis must be 'y' or 'z', got {up!r}")

    @property
    def hover_thrust_N(self) -> float:
        return self.mass_kg * self.g

    @classmethod
    def from_section(cls, sec: Section) -> QuadParams:
        model = sec.str("model", "quaternion", choices=MODEL_NAMES)
        rotors = RotorParams(
            arm_length_m=sec.float("arm_length_m", gt=0),
            k_f=sec.float("k_f", gt=0),
            k_tau=sec.float("k_tau", gt=0),
            f_max_N=sec.float("f_max_N", gt=0),
            motor_tau_s=sec.float("motor_tau_s", 0.0, ge=0),
        )
        p = cls(
            name=sec.str("name", "vehicle"),
            mass_kg=sec.float("mass_kg", gt=0),
            J=sec.inertia("J_kg_m2"),
            g=sec.float("g_m_s2", 9.81, gt=0),
            rotors=rotors,
            model=model,
        )
        if 4 * rotors.f_max_N <= p.hover_thrust_N:
            raise sec.fail(
                "f_max_N",
                f"is too small to hover: 4 x {rotors.f_max_N:g} N <= m g = "
                f"{p.hover_thrust_N:.3f} N",
            )
        return p

    @classmethod
    def load(cls, path: str, section: str = "vehicle") -> QuadParams:
        return cls.from_section(ConfigFile.load(path).section(section))
