"""Virtual (V, y up) and real (R, z up) frames and the mapping q_r←v (3.10)–(3.12).

q_r←v = ½ + ½i + ½j + ½k is a 120° rotation about (1, 1, 1)/√3, so
e_x,v → e_y,r, e_y,v (up) → e_z,r (up), e_z,v → e_x,r (SPEC 2).
The thesis labels the virtual axes south/up/east and the real ones east/north/down;
those labels are inconsistent with (3.10) and z_r up, so the mapping and the gravity
directions are taken as the truth here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import Array, qconj, qmul, qrotate

Q_R_FROM_V: Array = np.array([0.5, 0.5, 0.5, 0.5])
"""q_r←v (3.10)."""
Q_V_FROM_R: Array = qconj(Q_R_FROM_V)
"""q_r←v* — maps the real drone's state back into the virtual scene (phantom)."""

UP_V: Array = np.array([0.0, 1.0, 0.0])
UP_R: Array = np.array([0.0, 0.0, 1.0])


def vector_v_to_r(xi_v: ArrayLike) -> Array:
    """ξ_r = q_r←v ⊗ ξ_v ⊗ q_r←v* (3.11), for positions and velocities."""
    return qrotate(Q_R_FROM_V, xi_v)


def vector_r_to_v(xi_r: ArrayLike) -> Array:
    """Inverse of (3.11): ξ_v = q_r←v* ⊗ ξ_r ⊗ q_r←v."""
    return qrotate(Q_V_FROM_R, xi_r)


def attitude_v_to_r(q_v: ArrayLike) -> Array:
    """q_r = q_r←v ⊗ q_v ⊗ q_r←v* (3.12)."""
    return qmul(qmul(Q_R_FROM_V, q_v), Q_V_FROM_R)


def attitude_r_to_v(q_r: ArrayLike) -> Array:
    """Inverse of (3.12): q_v = q_r←v* ⊗ q_r ⊗ q_r←v."""
    return qmul(qmul(Q_V_FROM_R, q_r), Q_R_FROM_V)
