"""Collisions of the emulated drone with its world (docs/world.md).

The drone is a sphere of the airframe's radius r (``[vehicle] radius_m``). After each
control period of the plant (:meth:`slave.plant.Vehicle.step`) its centre p is checked
against the obstacles and the room's side walls and ceiling (the floor is the ground:
:func:`slave.plant.ground_contact`): with sd the signed distance of p to the nearest
surface and n its outward normal, the drone *touches* it when sd < r. The contact is
resolved as an inelastic one (:func:`resolve_contact`): p is put back on the surface,
p ← p + (r − sd) n, and the velocity into it removed, ξ̇ ← ξ̇ − min(ξ̇·n, 0) n, so the
drone slides along it. A contact that begins is a *collision*: counted, logged, and
with ``[world] on_collision = "cut"`` (the default) the motors stop and the drone falls
to the floor (:func:`crash_mode` takes the mode machine along: landing, then landed and
disarmed at touchdown).

The summary (:meth:`Contacts.summary`) reports the collisions, the smallest distance
between the drone's surface and an obstacle (and a wall) and the time within the
safety distance of an obstacle.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from common.link import Mode
from common.maths.quaternion import Array
from common.models.state import POS, VEL
from common.sim.emulated_drone import EmulatedDrone
from common.world.geometry import nearest_obstacle, nearest_wall
from common.world.world import World
from slave.modes import ModeState, Transition

MAX_EVENTS_KEPT = 200
CRASHABLE = frozenset({Mode.TAKEOFF, Mode.FLYING, Mode.HOLD})
"""Modes a collision with motor cut ends (landing already descends)."""


def resolve_contact(x: Array, normal: Array, depth_m: float) -> Array:
    """The state ``x`` pushed out of a surface by ``depth_m`` along its unit ``normal``,
    the velocity into the surface removed (an inelastic contact: the drone slides)."""
    out = np.array(x, float)
    n = np.asarray(normal, float)
    out[POS] += depth_m * n
    vn = float(out[VEL] @ n)
    if vn < 0.0:
        out[VEL] -= vn * n
    return out


class Contacts:
    """The drone's contacts with ``world`` and their statistics (module docstring)."""

    def __init__(self, world: World, radius_m: float, *, cut_motors: bool = True,
                 safety_distance_m: float = 0.5) -> None:
        self.world = world
        self.radius_m = radius_m
        self.cut_motors = cut_motors
        self.safety_distance_m = safety_distance_m
        self.collisions = 0
        self.events: list[dict[str, Any]] = []
        self.crashed = False  # motors cut by a collision, until the drone is on the ground
        self.min_obstacle_m = math.inf
        self.min_wall_m = math.inf
        self.time_within_safety_s = 0.0
        self._touching = False
        self._n = np.empty(3)

    def after_step(self, drone: EmulatedDrone, step_s: float) -> bool:
        """Check and resolve the drone's contacts after a plant step of ``step_s``;
        True when a collision began."""
        x = drone.state
        px, py, pz = float(x[0]), float(x[1]), float(x[2])
        w, r, n = self.world, self.radius_m, self._n
        d_obs, k = nearest_obstacle(w.packed, px, py, pz, n)
        n_obs = n.copy()
        d_wall = nearest_wall(w.lo, w.hi, px, py, pz, n)
        gap_obs, gap_wall = d_obs - r, d_wall - r
        self.min_obstacle_m = min(self.min_obstacle_m, gap_obs)
        self.min_wall_m = min(self.min_wall_m, gap_wall)
        if gap_obs < self.safety_distance_m:
            self.time_within_safety_s += step_s
        touching = gap_obs < 0.0 or gap_wall < 0.0
        began = touching and not self._touching
        if touching:
            speed = float(np.linalg.norm(x[VEL]))
            if gap_obs < 0.0:
                x = resolve_contact(x, n_obs, -gap_obs)
            if gap_wall < 0.0:
                x = resolve_contact(x, n, -gap_wall)
            drone.set_state(x)
            if began:
                self._collide(x, speed, "wall" if gap_wall < gap_obs else int(k), drone)
        self._touching = touching
        return began

    def _collide(self, x: Array, speed: float, what: int | str, drone: EmulatedDrone) -> None:
        self.collisions += 1
        if len(self.events) < MAX_EVENTS_KEPT:
            desc = what if isinstance(what, str) else (
                f"obstacle {what + 1} ({self.world.obstacles[what].describe()})")
            self.events.append({"position_r": [round(float(v), 3) for v in x[POS]],
                                "speed_m_s": round(speed, 3), "with": desc})
        if self.cut_motors and not self.crashed:
            drone.set_motors_off()
            self.crashed = True

    def landed(self) -> None:
        """The drone rests on the ground: a crash is over (the motors may start again)."""
        self.crashed = False
        self._touching = False

    def summary(self) -> dict[str, Any]:
        """``collisions``, ``min_obstacle_distance_m`` (surface to surface; None without
        obstacles or flight), ``min_wall_distance_m``, ``time_within_safety_s``, and the
        ``world`` in detail (name, file, seed, obstacles, the collision log)."""
        w = self.world

        def gap(v: float) -> float | None:
            return None if not math.isfinite(v) else round(v, 4)

        return {
            "collisions": self.collisions,
            "min_obstacle_distance_m": gap(self.min_obstacle_m),
            "min_wall_distance_m": gap(self.min_wall_m),
            "time_within_safety_s": round(self.time_within_safety_s, 4),
            "world": {"name": w.name, "file": w.path or None, "seed": w.seed,
                      "obstacles": len(w.obstacles), "radius_m": self.radius_m,
                      "safety_distance_m": self.safety_distance_m,
                      "on_collision": "cut" if self.cut_motors else "continue",
                      "collision_log": self.events},
        }


def crash_mode(ms: ModeState, t_s: float, position_r: tuple[float, float, float]
               ) -> tuple[ModeState, Transition | None]:
    """The mode after a collision that cut the motors: an airborne mode becomes landing
    (the drone falls; :mod:`slave.modes` ends it at touchdown), anything else stays."""
    if ms.mode not in CRASHABLE:
        return ms, None
    tr = Transition(t_s, ms.mode, Mode.LANDING, "collision")
    return replace(ms, mode=Mode.LANDING, entered_s=t_s, anchor_r=position_r), tr


def disarm_after_crash(ms: ModeState) -> ModeState:
    """Landed after a crash: disarmed (a new arm is needed, as after a failsafe)."""
    return replace(ms, armed=False) if ms.mode is Mode.LANDED and ms.armed else ms
