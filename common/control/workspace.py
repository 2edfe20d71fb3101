"""The virtual workspace box (3.9) and the obstacles drawn in the scene.

All coordinates are in the virtual frame V (y up), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.config import Section
from common.maths.quaternion import Array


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

    @property
    def lo(self) -> Array:
        return self.room.lo

    @property
    def hi(self) -> Array:
        return self.room.hi

    def clamp(self, position: Array, velocity: Array) -> tuple[Array, Array]:
        """Keep the virtual drone in the box (3.9): clamp the position and zero the
        outward velocity component on each face that is touched.

        Per axis on Python floats: it runs every simulation step of the virtual drone,
        where numpy's per-call overhead on 3-vectors (≈ 10 µs here) would cost more
        than the RK4 step itself.
        """
        p = [float(a) for a in position]
        v = [float(a) for a in velocity]
        for i, (lo, hi) in enumerate(zip(self.room.lo.tolist(), self.room.hi.tolist(),
                                         strict=True)):
            if p[i] <= lo:
                p[i] = lo
                v[i] = max(v[i], 0.0)
            elif p[i] >= hi:
                p[i] = hi
                v[i] = min(v[i], 0.0)
        return np.array(p), np.array(v)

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
