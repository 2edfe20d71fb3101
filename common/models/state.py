"""Rigid-body state of one vehicle or of N vehicles as one array.

Layout of the 13-vector (last axis): ξ (0:3), ξ̇ (3:6), q (6:10, scalar first), Ω (10:13).
Positions and velocities are in the inertial frame of the model (V or R), Ω in the
body frame. Batched runs use arrays of shape (N, 13). Code outside the numba kernels
indexes states with the named slices below (``x[POS]``, ``X[:, QUAT]``); the kernels
(:mod:`common.sim.kernels`, :mod:`common.sim.virtual_kernels`) keep literal indices,
which numba compiles to plain loads.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import IDENTITY, Array

STATE_DIM = 13
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)
REFERENCE = slice(0, 10)
"""ξ, ξ̇, q: the part of a state a reference carries. A reference vector (the kernels'
mapped ξ_ref, ξ̇_ref, q_ψr, ``REF_SIZE`` 10) has the same layout, so POS, VEL and QUAT
index it too."""


def make_state(
    position: ArrayLike = (0.0, 0.0, 0.0),
    velocity: ArrayLike = (0.0, 0.0, 0.0),
    attitude: ArrayLike = IDENTITY,
    body_rate: ArrayLike = (0.0, 0.0, 0.0),
) -> Array:
    """A 13-vector from its parts (broadcasts over leading axes)."""
    parts = np.broadcast_arrays(
        *(np.asarray(a, float) for a in (position, velocity)),
    )
    pos, vel = parts
    q = np.broadcast_to(np.asarray(attitude, float), (*pos.shape[:-1], 4))
    w = np.broadcast_to(np.asarray(body_rate, float), (*pos.shape[:-1], 3))
    return np.concatenate((pos, vel, q, w), axis=-1)
