"""Quaternion state-feedback controller (2.85)–(2.88), in the form of (3.13)–(3.16).

Translational law (2.85)–(2.86), with g the *upward* magnitude as in (3.13):

    F_u = −K_pt (ξ − ξ_ref) − K_dt (ξ̇ − ξ̇_ref) + m g e_up

Desired attitude: q_t is the shortest rotation taking the body up axis to F_u
(Euler–Rodrigues, (3.14)); q_d = q_t ⊗ q_ψ with q_ψ the yaw reference about e_up.
Rotational law (3.15), with the **body-frame** error q_e = q_d* ⊗ q as in (3.15) and
(2.70) (SPEC 4: (2.88) writes the world-frame error q ⊗ q_ref*, equal to first order):

    τ = J (−2 K_pa ln(q_e) − K_da (Ω − Ω_ref)) + Ω × J Ω      (J factor as in (3.15))

q_e is put in the q0 ≥ 0 hemisphere first, so the error rotation is the short way.
Thrust (3.16): T = ‖F_u‖ along body up. Vectorised over leading axes (N vehicles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.config import Section
from common.maths.quaternion import IDENTITY, Array, canonical, qconj, qlog_vec, qmul, shortest_arc

_AXES = {"y": 1, "z": 2}


@dataclass(frozen=True)
class QuaternionGains:
    """Positive-definite gain matrices K_pt, K_dt (translation), K_pa, K_da (attitude)."""

    K_pt: Array
    K_dt: Array
    K_pa: Array
    K_da: Array

    @classmethod
    def from_section(cls, sec: Section) -> QuaternionGains:
        return cls(
            sec.gain_matrix("K_pt"),
            sec.gain_matrix("K_dt"),
            sec.gain_matrix("K_pa"),
            sec.gain_matrix("K_da"),
        )

    @classmethod
    def diagonal(cls, k_pt: ArrayLike, k_dt: ArrayLike, k_pa: ArrayLike,
                 k_da: ArrayLike) -> QuaternionGains:
        def d(k: ArrayLike) -> Array:
            return np.diag(np.broadcast_to(np.asarray(k, float), (3,)))

        return cls(d(k_pt), d(k_dt), d(k_pa), d(k_da))


@dataclass(frozen=True)
class QuaternionController:
    """(2.85)–(2.88) / (3.13)–(3.16) for a vehicle of mass m, inertia J, up axis 'z'|'y'."""

    mass_kg: float
    J: Array
    gains: QuaternionGains
    g: float = 9.81
    up: str = "z"
    torque_scaled_by_J: bool = True

    @property
    def e_up(self) -> Array:
        e = np.zeros(3)
        e[_AXES[self.up]] = 1.0
        return e

    def force(self, xi: ArrayLike, xi_dot: ArrayLike, xi_ref: ArrayLike,
              xi_dot_ref: ArrayLike) -> Array:
        """Desired force F_u (2.85)–(2.86) / (3.13), inertial frame."""
        k = self.gains
        e = np.asarray(xi, float) - np.asarray(xi_ref, float)
        de = np.asarray(xi_dot, float) - np.asarray(xi_dot_ref, float)
        return -(e @ k.K_pt.T) - (de @ k.K_dt.T) + (self.mass_kg * self.g) * self.e_up

    def desired_attitude(self, F_u: ArrayLike, q_psi: ArrayLike = IDENTITY) -> Array:
        """q_d = q_t ⊗ q_ψ with q_t the shortest arc from e_up to F_u (3.14)."""
        F_u = np.asarray(F_u, float)
        q_t = shortest_arc(np.broadcast_to(self.e_up, F_u.shape), F_u)
        return qmul(q_t, q_psi)

    def torque(self, q: ArrayLike, omega: ArrayLike, q_d: ArrayLike,
               omega_ref: ArrayLike = (0.0, 0.0, 0.0)) -> Array:
        """Body torque (3.15) with the body-frame error q_e = q_d* ⊗ q (short way)."""
        k = self.gains
        omega = np.asarray(omega, float)
        q_e = canonical(qmul(qconj(q_d), q))
        alpha = -2.0 * (qlog_vec(q_e) @ k.K_pa.T) - ((omega - np.asarray(omega_ref)) @ k.K_da.T)
        Jw = omega @ self.J.T
        if self.torque_scaled_by_J:
            alpha = alpha @ self.J.T
        return alpha + np.cross(omega, Jw)

    def __call__(self, x: ArrayLike, xi_ref: ArrayLike, xi_dot_ref: ArrayLike,
                 q_psi: ArrayLike = IDENTITY) -> tuple[Array, Array]:
        """(T, τ) for state x (13,) or (N, 13): thrust ‖F_u‖ (3.16) and torque (3.15)."""
        x = np.asarray(x, float)
        F_u = self.force(x[..., 0:3], x[..., 3:6], xi_ref, xi_dot_ref)
        q_d = self.desired_attitude(F_u, q_psi)
        tau = self.torque(x[..., 6:10], x[..., 10:13], q_d)
        return np.linalg.norm(F_u, axis=-1), tau
