"""First-person camera of the operator page (thesis ch. 3: "a first-person view close to
the drone that can help the pilot not lose the orientation of the vehicle").

The camera sits on the virtual drone, a little ahead of its rotor discs, and looks along
the body's forward axis; its up vector is the body's up (thrust) axis, so the picture
rolls and pitches with the vehicle. With the attitude q_v of the drone (V frame, y up,
scalar first) and its position ξ_v:

    eye     = ξ_v + L_qv(r_eye)          r_eye: the eye in the body frame, (2.46)
    forward = L_qv(e_x),   up = L_qv(e_y)

Cues, drawn only in the tabs that use this camera (client-scoped viser nodes):

* the **horizon**: a ring at eye height, far away (``HORIZON_RADIUS_M``), which follows
  the eye horizontally and vertically, so it stays where the true horizon of an
  infinite floor would be; a pitch ladder of straight rungs at ±10° and ±20° of
  elevation (dashed below the horizon) straight ahead along the heading ψ. A level
  drone sees the horizon through the centre of the picture; a roll tilts it, a
  nose-down pitch lifts it;
* a pale **ground** out to the horizon under the room's floor (sky above the line,
  ground below it, also when the drone looks out of the room);
* the **boresight**: a "W" waterline mark fixed to the body ahead of the eye, i.e.
  always at the centre of the picture. Its offset from the horizon line is the
  attitude, as on an aircraft's attitude indicator.

Pure functions (poses, line segments) plus :class:`FirstPersonHud`, which owns the
nodes of one browser tab.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from common.control.virtual_pid import yaw_twist
from common.maths.quaternion import Array, qrotate

EYE_BODY_M: tuple[float, float, float] = (0.26, 0.05, 0.0)
"""The eye in the body frame (x forward, y up, z right): just past the front rotor discs
(0.156 + 0.088 m) and above the rotor plane, so the drone's own model stays behind."""
BORESIGHT_M = 2.0
"""Distance of the boresight mark ahead of the eye, m."""
HORIZON_RADIUS_M = 60.0
PITCH_LADDER_DEG: tuple[float, ...] = (-20.0, -10.0, 10.0, 20.0)
HORIZON_RGB = (40, 60, 110)
LADDER_RGB = (120, 135, 170)
LADDER_DISTANCE_M = 20.0
"""Farthest distance of the ladder's rungs; nearer when the drone is low, so that the
lowest rung (−20°) stays above the ground (only the angles show)."""
BORESIGHT_RGB = (255, 190, 0)
GROUND_RGB = (214, 210, 196)
NEAR_HIDE_M = 0.6
NEAR_SHOW_M = 0.8
"""A phantom closer than NEAR_HIDE_M to the eye is hidden in first person (its
ellipsoid's semi-axis is 0.24 m, its nose tick 0.28 m ahead), shown again beyond
NEAR_SHOW_M."""

_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class CameraPose:
    """A camera as viser takes it: eye position, point looked at, up direction (V)."""

    eye: Array
    look_at: Array
    up: Array


def first_person_pose(position_v: ArrayLike, attitude_v: ArrayLike,
                      eye_body_m: ArrayLike = EYE_BODY_M, look_m: float = 1.0) -> CameraPose:
    """The first-person camera of a drone at ξ_v with attitude q_v (see the module text):
    eye = ξ_v + L_q(r_eye), looking along L_q(e_x), up L_q(e_y)."""
    p = np.asarray(position_v, dtype=np.float64)
    q = np.asarray(attitude_v, dtype=np.float64)
    eye = p + qrotate(q, np.asarray(eye_body_m, dtype=np.float64))
    forward = qrotate(q, _EX)
    up = qrotate(q, _EY)
    return CameraPose(eye, eye + look_m * forward, up / np.linalg.norm(up))


def ring_segments(radius_m: float, elevation_deg: float = 0.0, n: int = 120,
                  dashed: bool = False) -> Array:
    """A horizontal circle seen from its centre at ``elevation_deg`` above the eye:
    radius R cos e at height R sin e, as ``n`` segments (every other one if dashed),
    shape (k, 2, 3)."""
    e = math.radians(elevation_deg)
    r, h = radius_m * math.cos(e), radius_m * math.sin(e)
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    pts = np.stack((r * np.cos(a), np.full_like(a, h), r * np.sin(a)), axis=1)
    seg = np.stack((pts[:-1], pts[1:]), axis=1)
    return seg[::2] if dashed else seg


def ladder_rung_segments(elevation_deg: float, distance_m: float = LADDER_DISTANCE_M,
                         half_width_deg: float = 9.0, gap_deg: float = 3.0) -> Array:
    """One rung of the pitch ladder in the heading frame (x along the heading ψ, y up):
    two straight bars at ``elevation_deg``, ``distance_m`` ahead, with a gap in the
    middle and an end tick pointing at the horizon; dashed (three pieces a side) below
    the horizon. Shape (k, 2, 3)."""
    d = distance_m
    y = d * math.tan(math.radians(elevation_deg))
    w, g = d * math.tan(math.radians(half_width_deg)), d * math.tan(math.radians(gap_deg))
    tick = -0.04 * d * math.copysign(1.0, elevation_deg)
    segs: list[list[list[float]]] = []
    for side in (-1.0, 1.0):
        zs = np.linspace(g, w, 6 if elevation_deg < 0 else 2)
        pairs = zip(zs[0::2], zs[1::2], strict=True) if elevation_deg < 0 else [(g, w)]
        for a, b in pairs:
            segs.append([[d, y, side * a], [d, y, side * b]])
        segs.append([[d, y, side * w], [d, y + tick, side * w]])
    return np.array(segs)


def boresight_segments(distance_m: float = BORESIGHT_M, size_m: float = 0.12) -> Array:
    """A "W" waterline mark in the body frame, ``distance_m`` ahead of the eye (in the
    plane x = const, y up, z right), shape (k, 2, 3)."""
    s = size_m
    zy = [(-2.4 * s, 0.0), (-0.9 * s, 0.0), (-0.45 * s, -0.5 * s), (0.0, 0.0),
          (0.45 * s, -0.5 * s), (0.9 * s, 0.0), (2.4 * s, 0.0)]
    pts = np.array([[distance_m, y, z] for z, y in zy])
    return np.stack((pts[:-1], pts[1:]), axis=1)


def horizon_elevation_deg(attitude_v: ArrayLike) -> float:
    """Angle of the camera's forward axis below the horizon, degrees (positive nose
    down): where the horizon line sits above the picture centre."""
    f = qrotate(np.asarray(attitude_v, dtype=np.float64), _EX)
    return -math.degrees(math.asin(max(-1.0, min(1.0, float(f[1])))))


class FirstPersonHud:
    """The horizon, pitch ladder and boresight of one browser tab (client-scoped nodes,
    created hidden; :meth:`show` and :meth:`follow` from the render thread)."""

    def __init__(self, client: Any, floor_y: float = 0.0,
                 eye_body_m: ArrayLike = EYE_BODY_M) -> None:
        self.scene = scene = client.scene
        self.floor_y = floor_y
        # ground out to the horizon, just under the room's floor: sky above the
        # horizon line, ground below it, also when looking out of the room
        self.ground = scene.add_cylinder(
            "/fpv_ground", radius=0.98 * HORIZON_RADIUS_M, height=0.002, color=GROUND_RGB,
            cast_shadow=False, receive_shadow=False, visible=False,
            wxyz=(math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0))
        self.frame = scene.add_frame("/fpv", show_axes=False, visible=False)
        scene.add_line_segments("/fpv/horizon", ring_segments(HORIZON_RADIUS_M),
                                HORIZON_RGB, thickness=2.5, thickness_units="screen")
        self.heading = scene.add_frame("/fpv/heading", show_axes=False)
        self.rungs = [scene.add_line_segments(f"/fpv/heading/ladder_{e:+.0f}",
                                              ladder_rung_segments(e, 1.0), LADDER_RGB,
                                              thickness=1.5, thickness_units="screen",
                                              scale=LADDER_DISTANCE_M)
                      for e in PITCH_LADDER_DEG]
        self._rung_m = LADDER_DISTANCE_M
        eye = np.asarray(eye_body_m, dtype=np.float64)
        # under the shared /virtual frame: it moves and turns with the drone by itself
        self.boresight = scene.add_line_segments(
            "/virtual/fpv_boresight", boresight_segments() + eye, BORESIGHT_RGB,
            thickness=3.0, thickness_units="screen", visible=False)
        self.shown = False
        self._trail_shadow: Any = None
        self._near: dict[str, Any] = {}  # shadows of the phantoms too close to the eye

    def show(self, on: bool) -> None:
        if on == self.shown:
            return
        self.frame.visible = on
        self.boresight.visible = on
        self.ground.visible = on
        # The drone's own trail runs a few centimetres under the eye and would fill the
        # picture: this tab gets a hidden variant of it (client nodes shadow the
        # server's); removing the variant brings the shared trail back.
        if on:
            self._trail_shadow = self.scene.add_frame("/trails/virtual", show_axes=False,
                                                      visible=False)
        elif self._trail_shadow is not None:
            self._trail_shadow.remove()
            self._trail_shadow = None
        if not on:
            for h in self._near.values():
                h.remove()
            self._near.clear()
        self.shown = on

    def hide_near(self, eye: Array, nodes: dict[str, Array | None]) -> None:
        """Hide, in this tab only, the nodes (e.g. ``/phantom``) whose position is within
        ``NEAR_HIDE_M`` of the eye — a camera inside the translucent phantom sees only its
        inside — and show them again beyond ``NEAR_SHOW_M`` (hysteresis)."""
        for name, pos in nodes.items():
            d = math.inf if pos is None else float(np.linalg.norm(np.asarray(pos) - eye))
            if d < NEAR_HIDE_M and name not in self._near:
                self._near[name] = self.scene.add_frame(name, show_axes=False,
                                                        visible=False)
            elif d > NEAR_SHOW_M and name in self._near:
                self._near.pop(name).remove()

    def follow(self, pose: CameraPose, attitude_v: ArrayLike) -> None:
        """Keep the horizon centred on the eye and the ladder along the heading ψ."""
        self.frame.position = pose.eye
        self.ground.position = (float(pose.eye[0]), self.floor_y - 0.02, float(pose.eye[2]))
        self.heading.wxyz = yaw_twist(np.asarray(attitude_v, dtype=np.float64))
        d = ladder_distance_m(float(pose.eye[1]) - self.floor_y)
        if abs(d - self._rung_m) > 0.1 * self._rung_m:
            for r in self.rungs:
                r.scale = d
            self._rung_m = d


def ladder_distance_m(height_m: float, lowest_deg: float = min(PITCH_LADDER_DEG)) -> float:
    """How far ahead the rungs can be with the lowest one above the ground, seen from
    ``height_m`` above the floor (between 0.3 m and :data:`LADDER_DISTANCE_M`)."""
    t = math.tan(math.radians(abs(lowest_deg)))
    return float(np.clip(0.9 * max(height_m, 0.0) / t, 0.3, LADDER_DISTANCE_M))
