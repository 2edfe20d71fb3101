"""Quaternion rigid-body model of the quadrotor (2.60)–(2.62).

    m ξ̈ = L_q(F_th) + m g⃗,   q̇ = ½ q ⊗ (0, Ω),   J Ω̇ = τ − Ω × J Ω

with F_th = (total thrust) · b_up in the body frame. The up axis is configurable:
'z' for the real frame R (gravity (0, 0, −g), thrust along body +z) and 'y' for the
virtual frame V (gravity (0, −g, 0), thrust along body +y). This is the model of both
the virtual drone (master) and the emulated real drone (slave).

State: the 13-vector of :mod:`common.models.state`; vectorised over leading axes, so
the same object integrates one vehicle (13,) or N vehicles (N, 13).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.state import OMEGA, POS, QUAT, VEL

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class QuaternionModel:
    """(2.60)–(2.62) for a body of mass ``mass_kg`` and body inertia ``J``."""

    mass_kg: float
    J: Array
    g: float = 9.81
    up: str = "z"
    _J_inv: Array = field(init=False, repr=False)
    _gravity: Array = field(init=False, repr=False)
    _up_index: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.up not in ("y", "z"):
            raise ValueError(f"up axis must be 'y' or 'z', got {self.up!r}")
        J = np.asarray(self.J, dtype=np.float64)
        object.__setattr__(self, "J", J)
        object.__setattr__(self, "_J_inv", np.linalg.inv(J))
        gvec = np.zeros(3)
        gvec[_AXES[self.up]] = -self.g
        object.__setattr__(self, "_gravity", gvec)
        object.__setattr__(self, "_up_index", _AXES[self.up])

    @classmethod
    def from_params(cls, p: QuadParams, up: str = "z") -> QuaternionModel:
        return cls(p.mass_kg, p.inertia_in(up), p.g, up)

    @property
    def gravity(self) -> Array:
        """g⃗ in the inertial frame of this model."""
        return self._gravity

    @property
    def up_axis(self) -> Array:
        e = np.zeros(3)
        e[self._up_index] = 1.0
        return e

    def derivative(self, x: ArrayLike, thrust_N: ArrayLike, torque_Nm: ArrayLike) -> Array:
        """ẋ = f(x, u) of (2.60)–(2.62); thrust (...,), torque (..., 3)."""
        x = np.asarray(x, dtype=np.float64)
        T = np.asarray(thrust_N, dtype=np.float64)
        tau = np.asarray(torque_Nm, dtype=np.float64)
        q = x[..., QUAT]
        w = x[..., OMEGA]
        q0, qv = q[..., 0:1], q[..., 1:4]
        dx = np.empty(np.broadcast_shapes(x.shape, (*T.shape, 13)))
        dx[..., POS] = x[..., VEL]
        # L_q(T b_up) / m: the body up axis rotated to the inertial frame (a column of R(q)).
        b = _rotated_axis(q, self._up_index)
        dx[..., VEL] = (T / self.mass_kg)[..., None] * b + self._gravity
        # q̇ = ½ q ⊗ (0, Ω)  (2.61)
        dx[..., 6:7] = -0.5 * np.sum(qv * w, axis=-1, keepdims=True)
        dx[..., 7:10] = 0.5 * (q0 * w + np.cross(qv, w))
        # J Ω̇ = τ − Ω × J Ω  (2.62)
        Jw = w @ self.J.T
        dx[..., OMEGA] = (tau - np.cross(w, Jw)) @ self._J_inv.T
        return dx

    def hover_input(self) -> tuple[float, Array]:
        """Thrust and torque that hold the vehicle still when level."""
        return self.mass_kg * self.g, np.zeros(3)

    def energy(self, x: ArrayLike) -> Array:
        """Total mechanical energy ½ m ‖ξ̇‖² + ½ Ωᵀ J Ω − m g⃗·ξ (for conservation tests)."""
        x = np.asarray(x, dtype=np.float64)
        v, w, p = x[..., VEL], x[..., OMEGA], x[..., POS]
        return (
            0.5 * self.mass_kg * np.sum(v * v, -1)
            + 0.5 * np.sum(w * (w @ self.J.T), -1)
            - self.mass_kg * np.sum(p * self._gravity, -1)
        )

    def angular_momentum_inertial(self, x: ArrayLike) -> Array:
        """h = L_q(J Ω), conserved when τ = 0."""
        from common.maths.quaternion import qrotate

        x = np.asarray(x, dtype=np.float64)
        return qrotate(x[..., QUAT], x[..., OMEGA] @ self.J.T)


def _rotated_axis(q: Array, k: int) -> Array:
    """Column k of R(q): L_q(e_k), without building the matrix."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    if k == 2:
        cols = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    elif k == 1:
        cols = (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x))
    else:
        cols = (1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y))
    return np.stack(cols, axis=-1)
