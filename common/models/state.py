"""Rigid-body state of one vehicle or of N vehicles as one array.

Layout of the 13-vector (last axis): ξ (0:3), ξ̇ (3:6), q (6:10, scalar first), Ω (10:13).
Positions and velocities are in the inertial frame of the model (V or R), Ω in the
body frame. Batched runs use arrays of shape (N, 13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from common.maths.quaternion import IDENTITY, Array

STATE_DIM = 13
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)


@dataclass(frozen=True)
class VehicleState:
    """ξ, ξ̇, q, Ω of one vehicle, with the array view used by the integrators."""

    position: Array
    velocity: Array
    attitude: Array
    body_rate: Array

    @classmethod
    def hover_at(cls, position: ArrayLike, attitude: ArrayLike = IDENTITY) -> VehicleState:
        return cls(np.asarray(position, float), np.zeros(3), np.asarray(attitude, float),
                   np.zeros(3))

    @classmethod
    def from_array(cls, x: ArrayLike) -> VehicleState:
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (STATE_DIM,):
            raise ValueError(f"a vehicle state has shape (13,), got {x.shape}")
        return cls(x[POS].copy(), x[VEL].copy(), x[QUAT].copy(), x[OMEGA].copy())

    def to_array(self) -> Array:
        return np.concatenate((self.position, self.velocity, self.attitude, self.body_rate))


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
