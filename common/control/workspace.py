"""The virtual workspace box (3.9) and the obstacles drawn in the scene.

All coordinates are in the virtual frame V (y up), metres.
"""

from __future__ import annotations

from collections.abc import MutableSequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from common.config import Section
from common.maths.quaternion import Array
from common.models.state import POS, VEL

#: Faces of the box (3.9) as bits of :meth:`Workspace.clamp_state`.
FACE_X_LO, FACE_X_HI, FACE_FLOOR, FACE_CEILING, FACE_Z_LO, FACE_Z_HI = (1 << i for i in range(6))
#: Every face but the floor: the walls and the ceiling.
FACES_WALLS = FACE_X_LO | FACE_X_HI | FACE_CEILING | FACE_Z_LO | FACE_Z_HI


def clamp_axis(x: MutableSequence[float], i: int, lo: float, hi: float) -> int:
    """The box (3.9) on axis ``i`` of a state, in place: at the face lo or hi (reached
    or passed), the position x[i] is clamped and the outward velocity x[3 + i] zeroed.

    Returns the face's bit (:data:`FACE_X_LO` … :data:`FACE_Z_HI`), 0 when nothing was
    done. Plain floats in the subset numba compiles: :meth:`Workspace.clamp_state` and
    the batched virtual drone (:mod:`common.sim.virtual_kernels`) both call it."""
    p = x[i]
    if p <= lo:
        if p < lo or x[3 + i] < 0.0:
            x[i] = lo
            x[3 + i] = max(x[3 + i], 0.0)
            return 1 << (2 * i)
    elif p >= hi:
        if p > hi or x[3 + i] > 0.0:
            x[i] = hi
            x[3 + i] = min(x[3 + i], 0.0)
            return 2 << (2 * i)
    return 0


@dataclass(frozen=True)
class Box:
    """An axis-aligned box [lo, hi] in V."""

    lo: Array
    hi: Array

    def contains(self, p: Array, margin: float = 0.0) -> bool:
        p = np.asarray(p)
        return bool(np.all(p >= self.lo - margin) and np.all(p <= self.hi + margin))

    @property
    def size(self) -> Array:
        return self.hi - self.lo

    @property
    def center(self) -> Array:
        return 0.5 * (self.lo + self.hi)


@dataclass(frozen=True)
class Workspace:
    """x1 ≤ x_v ≤ x2, y1 ≤ y_v ≤ y2, z1 ≤ z_v ≤ z2 (3.9), y_v up; plus obstacles."""

    room: Box
    obstacles: tuple[Box, ...] = field(default_factory=tuple)

    CONFIG_KEYS: ClassVar[tuple[str, ...]] = ("lo_m", "hi_m", "obstacles")

    @property
    def lo(self) -> Array:
        return self.room.lo

    @property
    def hi(self) -> Array:
        return self.room.hi

    @cached_property
    def _bounds(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.room.lo.tolist(), self.room.hi.tolist(), strict=True))

    def clamp(self, position: Array, velocity: Array) -> tuple[Array, Array]:
        """Keep the virtual drone in the box (3.9): clamp the position and zero the
        outward velocity component on each face that is touched (:meth:`clamp_state`
        on copies)."""
        x = [float(a) for a in position] + [float(a) for a in velocity]
        self.clamp_state(x)
        return np.array(x[POS]), np.array(x[VEL])

    def clamp_state(self, x: list[float]) -> int:
        """The box (3.9) in place on a state list (position x[POS], velocity x[VEL]):
        on each face reached, clamp the position and zero the outward velocity.

        Returns the faces where the state was changed, as bits
        :data:`FACE_X_LO` … :data:`FACE_Z_HI` (0 when nothing was done). Per axis on
        Python floats: it runs every simulation step of the virtual drone, where numpy's
        per-call overhead on 3-vectors (≈ 10 µs here) would cost more than the RK4 step.
        """
        faces = 0
        for i, (lo, hi) in enumerate(self._bounds):
            faces |= clamp_axis(x, i, lo, hi)
        return faces

    @classmethod
    def from_section(cls, sec: Section) -> Workspace:
        lo = sec.vector("lo_m", 3)
        hi = sec.vector("hi_m", 3)
        if np.any(hi <= lo):
            raise sec.fail("hi_m", f"must be > lo_m on every axis, got lo={lo.tolist()} "
                           f"hi={hi.tolist()}")
        obstacles = []
        for i, ob in enumerate(sec.data.get("obstacles", [])):
            osec = Section(sec.path, f"{sec.name}.obstacles[{i}]", ob)
            olo, ohi = osec.vector("lo_m", 3), osec.vector("hi_m", 3)
            if np.any(ohi <= olo):
                raise osec.fail("hi_m", "must be > lo_m on every axis")
            obstacles.append(Box(olo, ohi))
        return cls(Box(lo, hi), tuple(obstacles))
