"""Distances and ray casts against the primitives of a world (real frame R, z up, metres).

A world is packed as one float64 array of obstacles, a row each (layout ``O_*`` below),
and the room, the ``[workspace]`` box as an axis-aligned box (lo, hi) in R whose bottom
is the floor. Two obstacle kinds:

* **box**: centre c, half extents h, a yaw ψ about z. A point p is taken into the box's
  frame, d = R_z(−ψ)(p − c), and the signed distance is that of an axis-aligned box,
  sd = ‖max(|d| − h, 0)‖ outside and max_i(|d_i| − h_i) (≤ 0) inside;
* **cylinder**: vertical axis through c, radius r, half height h_z; the same with the
  2D pair (ρ − r, |d_z| − h_z), ρ the horizontal distance from the axis.

The walls of the room are the four sides and the ceiling (the floor is the ground the
vehicle lands on: :mod:`slave.plant` handles it). A ray starting inside the room always
ends on it, the floor included (a downward ranger sees the floor).

Ray casts use the slab method (Kay and Kajiya) in the box's frame and the quadratic of
the side with the two caps for the cylinder. Every function is a scalar loop that
numba compiles (``cache=True``); without numba the same code runs as Python.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from common.maths.quaternion import Array
from common.sim.kernels import HAVE_NUMBA

KIND_BOX = 0.0
KIND_CYLINDER = 1.0

O_KIND, O_CX, O_CY, O_CZ, O_A, O_B, O_C, O_COS, O_SIN, O_BOUND = range(10)
"""Row layout: kind, centre (3), box half extents (a, b, c) or cylinder (radius, half
height, unused), cos ψ, sin ψ, the radius of its bounding sphere."""
O_SIZE = 10

NO_HIT = math.inf
"""The range of a ray that meets nothing (never happens from inside the room)."""


def _jit(f: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True)`` or the identity without numba."""
    if HAVE_NUMBA:
        import numba

        return numba.njit(cache=True, error_model="numpy")(f)
    return f


def pack_box(center: Array, size: Array, yaw_rad: float) -> Array:
    """One obstacle row of a box of full ``size`` (m) at ``center``, yawed by ``yaw_rad``."""
    row = np.zeros(O_SIZE)
    row[O_KIND] = KIND_BOX
    row[O_CX:O_CZ + 1] = center
    row[O_A:O_C + 1] = 0.5 * np.asarray(size, float)
    row[O_COS], row[O_SIN] = math.cos(yaw_rad), math.sin(yaw_rad)
    row[O_BOUND] = float(np.linalg.norm(row[O_A:O_C + 1]))
    return row


def pack_cylinder(center: Array, radius_m: float, height_m: float) -> Array:
    """One obstacle row of a vertical cylinder centred at ``center``."""
    row = np.zeros(O_SIZE)
    row[O_KIND] = KIND_CYLINDER
    row[O_CX:O_CZ + 1] = center
    row[O_A], row[O_B] = radius_m, 0.5 * height_m
    row[O_COS] = 1.0
    row[O_BOUND] = math.hypot(radius_m, 0.5 * height_m)
    return row


@_jit
def obstacle_distance(obs: Array, k: int, px: float, py: float, pz: float,
                      normal: Array) -> float:
    """Signed distance from (px, py, pz) to obstacle row ``k`` (negative inside); writes
    the outward unit normal at the nearest surface point into ``normal`` (3,)."""
    dx, dy, dz = px - obs[k, O_CX], py - obs[k, O_CY], pz - obs[k, O_CZ]
    c, s = obs[k, O_COS], obs[k, O_SIN]
    if obs[k, O_KIND] == KIND_BOX:
        lx, ly = c * dx + s * dy, -s * dx + c * dy  # R_z(−ψ) d
        q0, q1, q2 = abs(lx) - obs[k, O_A], abs(ly) - obs[k, O_B], abs(dz) - obs[k, O_C]
        sx, sy, sz = (1.0 if lx >= 0 else -1.0), (1.0 if ly >= 0 else -1.0), \
            (1.0 if dz >= 0 else -1.0)
        if q0 > 0 or q1 > 0 or q2 > 0:
            e0, e1, e2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
            d = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            nx, ny, nz = sx * e0 / d, sy * e1 / d, sz * e2 / d
        else:
            d = max(q0, q1, q2)
            nx = sx if q0 == d else 0.0
            ny = sy if (q1 == d and nx == 0.0) else 0.0
            nz = sz if (nx == 0.0 and ny == 0.0) else 0.0
        normal[0], normal[1], normal[2] = c * nx - s * ny, s * nx + c * ny, nz
        return d
    rho = math.sqrt(dx * dx + dy * dy)
    q0, q1 = rho - obs[k, O_A], abs(dz) - obs[k, O_B]
    ux, uy = (dx / rho, dy / rho) if rho > 1e-12 else (1.0, 0.0)
    sz = 1.0 if dz >= 0 else -1.0
    if q0 > 0 or q1 > 0:
        e0, e1 = max(q0, 0.0), max(q1, 0.0)
        d = math.sqrt(e0 * e0 + e1 * e1)
        normal[0], normal[1], normal[2] = ux * e0 / d, uy * e0 / d, sz * e1 / d
        return d
    if q0 >= q1:
        normal[0], normal[1], normal[2] = ux, uy, 0.0
        return q0
    normal[0], normal[1], normal[2] = 0.0, 0.0, sz
    return q1


@_jit
def nearest_obstacle(obs: Array, px: float, py: float, pz: float, normal: Array) -> tuple[
        float, int]:
    """(signed distance, row) of the nearest obstacle to the point ((inf, −1) with none);
    its outward normal in ``normal``."""
    best, idx = math.inf, -1
    n = np.empty(3)
    for k in range(obs.shape[0]):
        d = obstacle_distance(obs, k, px, py, pz, n)
        if d < best:
            best, idx = d, k
            normal[0], normal[1], normal[2] = n[0], n[1], n[2]
    return best, idx


@_jit
def nearest_wall(lo: Array, hi: Array, px: float, py: float, pz: float,
                 normal: Array) -> float:
    """Distance from the point to the nearest side wall or the ceiling of the room
    [lo, hi] (negative beyond it); the inward normal of that wall in ``normal``."""
    best = math.inf
    for i, p in enumerate((px, py)):
        for d, sign in ((p - lo[i], 1.0), (hi[i] - p, -1.0)):
            if d < best:
                best = d
                normal[0], normal[1], normal[2] = 0.0, 0.0, 0.0
                normal[i] = sign
    d = hi[2] - pz
    if d < best:
        best = d
        normal[0], normal[1], normal[2] = 0.0, 0.0, -1.0
    return best


@_jit
def ray_obstacle(obs: Array, k: int, ox: float, oy: float, oz: float, ux: float,
                 uy: float, uz: float) -> float:
    """Distance along the unit ray o + t u (t ≥ 0) to obstacle row ``k``; ``NO_HIT``
    when it misses (0 from inside)."""
    dx, dy, dz = ox - obs[k, O_CX], oy - obs[k, O_CY], oz - obs[k, O_CZ]
    if obs[k, O_KIND] == KIND_BOX:
        c, s = obs[k, O_COS], obs[k, O_SIN]
        o = (c * dx + s * dy, -s * dx + c * dy, dz)
        u = (c * ux + s * uy, -s * ux + c * uy, uz)
        h = (obs[k, O_A], obs[k, O_B], obs[k, O_C])
        t0, t1 = -math.inf, math.inf
        for i in range(3):
            if abs(u[i]) < 1e-15:
                if abs(o[i]) > h[i]:
                    return NO_HIT
                continue
            a, b = (-h[i] - o[i]) / u[i], (h[i] - o[i]) / u[i]
            if a > b:
                a, b = b, a
            t0, t1 = max(t0, a), min(t1, b)
            if t0 > t1:
                return NO_HIT
        if t1 < 0.0:
            return NO_HIT
        return max(t0, 0.0)
    r, hz = obs[k, O_A], obs[k, O_B]
    best = NO_HIT
    if abs(dz) <= hz and dx * dx + dy * dy <= r * r:
        return 0.0
    a = ux * ux + uy * uy
    if a > 1e-15:  # the side
        b = dx * ux + dy * uy
        cc = dx * dx + dy * dy - r * r
        disc = b * b - a * cc
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            if t >= 0.0 and abs(dz + t * uz) <= hz:
                best = t
    if abs(uz) > 1e-15:  # the caps
        for zc in (hz, -hz):
            t = (zc - dz) / uz
            if 0.0 <= t < best:
                x, y = dx + t * ux, dy + t * uy
                if x * x + y * y <= r * r:
                    best = t
    return best


@_jit
def ray_room(lo: Array, hi: Array, ox: float, oy: float, oz: float, ux: float, uy: float,
             uz: float) -> float:
    """Distance along the unit ray from a point inside the room to its boundary (walls,
    ceiling or floor)."""
    best = NO_HIT
    for i, (o, u) in enumerate(((ox, ux), (oy, uy), (oz, uz))):
        if u > 1e-15:
            best = min(best, (hi[i] - o) / u)
        elif u < -1e-15:
            best = min(best, (lo[i] - o) / u)
    return max(best, 0.0)


@_jit
def first_hit(obs: Array, ox: float, oy: float, oz: float, ux: float, uy: float, uz: float,
              best: float) -> float:
    """The nearest obstacle along the unit ray, if nearer than ``best``: an obstacle whose
    bounding sphere the ray misses, or meets only beyond ``best``, is skipped (the
    slab and quadratic tests run only where they can matter)."""
    for k in range(obs.shape[0]):
        vx, vy, vz = obs[k, O_CX] - ox, obs[k, O_CY] - oy, obs[k, O_CZ] - oz
        br = obs[k, O_BOUND]
        tca = vx * ux + vy * uy + vz * uz
        if tca - br > best:
            continue
        d2 = vx * vx + vy * vy + vz * vz - tca * tca
        if d2 > br * br:
            continue
        t = ray_obstacle(obs, k, ox, oy, oz, ux, uy, uz)
        if t < best:
            best = t
    return best


@_jit
def cast_rays(obs: Array, lo: Array, hi: Array, room: bool, origins: Array, dirs: Array,
              out: Array) -> None:
    """For each ray i (origin ``origins[i]``, unit direction ``dirs[i]``) the distance to
    the first surface it meets, into ``out[i]`` (the room's boundary when ``room``)."""
    for i in range(dirs.shape[0]):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        ux, uy, uz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        best = ray_room(lo, hi, ox, oy, oz, ux, uy, uz) if room else NO_HIT
        out[i] = first_hit(obs, ox, oy, oz, ux, uy, uz, best)


def warm_up() -> None:
    """Compile (or load from the cache) the kernels before a loop needs them."""
    obs = np.stack([pack_box(np.array([1.0, 0, 1]), np.ones(3), 0.3),
                    pack_cylinder(np.array([-1.0, 0, 1]), 0.2, 2.0)])
    lo, hi = np.array([-4.0, -4, 0]), np.array([4.0, 4, 3])
    n = np.empty(3)
    nearest_obstacle(obs, 0.0, 0.0, 1.0, n)
    nearest_wall(lo, hi, 0.0, 0.0, 1.0, n)
    out = np.empty(2)
    cast_rays(obs, lo, hi, True, np.zeros((2, 3)) + 1.0, np.eye(3)[:2].copy(), out)
    q, pos = np.array([1.0, 0, 0, 0]), np.array([0.0, 0, 1])
    sense_beams(obs, lo, hi, np.eye(3)[:2].copy(), np.ones(2), 0, 2, q, pos, 0.0,
                np.zeros(2), np.zeros(2, np.bool_), 0.1, np.empty(2), np.empty((2, 3)),
                np.empty((2, 3)), np.empty(2))


@_jit
def sense_beams(obs: Array, lo: Array, hi: Array, beams: Array, limits: Array, i0: int,
                i1: int, q: Array, pos: Array, t_s: float, noise: Array, lost: Array,
                range_min_m: float, out_t: Array, out_o: Array, out_d: Array,
                out_r: Array) -> None:
    """The beams i0..i1 of a range sensor at attitude ``q`` (unit, scalar first) and
    position ``pos``: each body beam b turned into d = L_q(b) (2.46), cast from ``pos``
    against the obstacles and the room, and returned as r = t + noise[i] when
    range_min_m ≤ t ≤ limits[i], inf beyond the limit, NaN below range_min_m or where
    ``lost[i]`` (a dropout). Writes the sample time, origin, direction and range of each."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    ox, oy, oz = pos[0], pos[1], pos[2]
    for i in range(i0, i1):
        bx, by, bz = beams[i, 0], beams[i, 1], beams[i, 2]
        ux = r00 * bx + r01 * by + r02 * bz
        uy = r10 * bx + r11 * by + r12 * bz
        uz = r20 * bx + r21 * by + r22 * bz
        best = first_hit(obs, ox, oy, oz, ux, uy, uz, ray_room(lo, hi, ox, oy, oz, ux, uy, uz))
        if lost[i] or best < range_min_m:
            r = math.nan
        elif best > limits[i]:
            r = math.inf
        else:
            r = best + noise[i]
        out_t[i] = t_s
        out_o[i, 0], out_o[i, 1], out_o[i, 2] = ox, oy, oz
        out_d[i, 0], out_d[i, 1], out_d[i, 2] = ux, uy, uz
        out_r[i] = r
