"""(A) The 3D scene of the page: its lights, the workspace and the nodes the render
thread moves (scene tree in :mod:`master.ui.scene`).

Per render tick the bodies move (:meth:`View3D.draw_bodies`); per new snapshot the
ground marks, trails, reference path and target follow (:meth:`View3D.draw_marks`).
"""

from __future__ import annotations

import numpy as np
import viser

from common.control.workspace import Workspace
from common.maths.quaternion import IDENTITY, Array
from master.ui.config import UiConfig
from master.ui.history import Trail
from master.ui.map_view import MapDraw, TileKey
from master.ui.scene import (
    add_ground_marks,
    add_phantom,
    add_predicted,
    add_reference,
    add_target,
    add_trails,
    add_virtual_drone,
    add_workspace,
    place_ground_mark,
    polyline_segments,
    spin,
)
from master.ui.snapshot import UiSnapshot, VehicleView


class View3D:
    """The shared 3D scene (every tab sees it; only the cameras are per tab)."""

    def __init__(self, scene: viser.SceneApi, initial_camera: viser.InitialCameraConfig,
                 config: UiConfig, workspace: Workspace) -> None:
        self.scene = scene
        self.config = config
        self._floor_y = float(workspace.room.lo[1])
        scene.set_up_direction("+y")
        # Software WebGL (no GPU) renders several times faster without shadows and
        # without the HDRI environment light; both are configurable.
        scene.configure_default_lights(True, cast_shadow=config.shadows)
        # type: ignore: a str that UiConfig checked against ENVIRONMENTS, viser's names
        scene.configure_environment_map(None if config.environment == "none"
                                        else config.environment)  # type: ignore[arg-type]
        if config.environment == "none":  # without the HDRI, light the scene from the sky
            scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255),
                                       ground_color=(170, 165, 160), intensity=1.6)
        scene.world_axes.visible = False
        add_workspace(scene, workspace)
        self._drone = add_virtual_drone(scene, config.arm_scale_m)
        self._phantom = add_phantom(scene)
        self._fleet: dict[str, viser.FrameHandle] = {}
        self._predicted = add_predicted(scene)
        self._trails = add_trails(scene)
        self._trail_versions = [-1, -1]
        self._reference = add_reference(scene)
        self._target = add_target(scene, self._floor_y)
        self._ground = add_ground_marks(scene)
        self._ref_shown: Array | None = None
        self._target_shown: Array | None = None
        self._map_tiles: dict[TileKey, viser.PointCloudHandle] = {}
        room = workspace.room
        c = room.center
        initial_camera.position = (float(c[0] - 0.8 * room.size[0]),
                                   float(room.lo[1] + 0.9 * room.size[1] + 1.0),
                                   float(c[2] + 0.8 * room.size[2]))
        initial_camera.look_at = (float(c[0]), float(room.lo[1] + 0.5), float(c[2]))

    def draw_bodies(self, snap: UiSnapshot, dt: float, show_predicted: bool) -> None:
        """The virtual drone (its rotors advanced by ``dt``), the phantom, the fleet's
        phantoms and, when ``show_predicted``, the predicted phantom."""
        root = self._drone.root
        root.position = snap.virtual_position
        root.wxyz = snap.virtual_attitude
        spin(self._drone, snap.rotor_speeds, self.config.rotor_visual_gain, dt)
        if snap.phantom_position is not None:
            self._phantom.position = snap.phantom_position
            self._phantom.wxyz = (snap.phantom_attitude if snap.phantom_attitude is not None
                                  else IDENTITY)
            self._phantom.visible = True
        else:
            self._phantom.visible = False
        self._draw_fleet(snap.fleet)
        if snap.predicted_position is not None and show_predicted:
            self._predicted.position = snap.predicted_position
            self._predicted.wxyz = (snap.predicted_attitude
                                    if snap.predicted_attitude is not None else IDENTITY)
            self._predicted.visible = True
        else:
            self._predicted.visible = False

    def _draw_fleet(self, fleet: tuple[VehicleView, ...]) -> None:
        for v in fleet:
            h = self._fleet.get(v.id)
            if h is None:
                h = self._fleet[v.id] = add_phantom(self.scene, f"/fleet/{v.id}")
            if v.position is not None:
                h.position = v.position
                h.wxyz = v.attitude if v.attitude is not None else IDENTITY
            h.visible = v.position is not None

    def draw_marks(self, virtual: Array, phantom: Array | None, trails: tuple[Trail, Trail],
                   show_trails: bool, reference: Array | None, target: Array | None) -> None:
        """The floor marks under ``virtual`` and ``phantom``, the (virtual, phantom)
        ``trails`` unless hidden, the ``reference`` path and the click-to-fly ``target``."""
        place_ground_mark(self.scene, self._ground[0], "virtual", virtual, self._floor_y)
        place_ground_mark(self.scene, self._ground[1], "phantom", phantom, self._floor_y)
        self._draw_trails(trails, show_trails)
        self._draw_reference(reference)
        self._draw_target(target)

    def draw_map(self, update: MapDraw) -> None:
        """The occupied voxels of the tiles in ``update`` (:mod:`master.ui.map_view`): one
        point cloud per tile, ``/map/tile_<a>_<b>``, square points one voxel wide; a tile
        left empty is removed. The first-person camera sees the same nodes."""
        res = update.geometry.resolution_m
        for key, (points, colors) in update.tiles.items():
            old = self._map_tiles.pop(key, None)
            if old is not None:
                old.remove()
            if len(points):
                self._map_tiles[key] = self.scene.add_point_cloud(
                    f"/map/tile_{key[0]}_{key[1]}", points, colors, point_size=res,
                    point_shape="square", precision="float32", point_shading="flat")

    def clear_map(self) -> None:
        """Remove every tile (a replay seeking before the map's first keyframe)."""
        for h in self._map_tiles.values():
            h.remove()
        self._map_tiles.clear()

    @property
    def map_tiles(self) -> dict[TileKey, viser.PointCloudHandle]:
        """The drawn tiles (read-only use: tests)."""
        return self._map_tiles

    def forget_trails(self) -> None:
        """Redraw the trails next time even if their versions look unchanged (the
        histories were rebuilt)."""
        self._trail_versions = [-1, -1]

    def _draw_trails(self, trails: tuple[Trail, Trail], show: bool) -> None:
        for i, (handle, trail) in enumerate(zip(self._trails, trails, strict=True)):
            handle.visible = show and len(trail) > 1
            if show and len(trail) > 1 and self._trail_versions[i] != trail.version:
                handle.points = trail.segments().astype(np.float32)
                self._trail_versions[i] = trail.version

    def _draw_reference(self, ref: Array | None) -> None:
        if ref is self._ref_shown:
            return
        if ref is None:
            self._reference.visible = False
        elif self._ref_shown is None or not np.array_equal(ref, self._ref_shown):
            self._reference.points = polyline_segments(ref).astype(np.float32)
            self._reference.visible = True
        self._ref_shown = ref

    def _draw_target(self, target: Array | None) -> None:
        if target is None:
            self._target.visible = False
            return
        if self._target_shown is not None and np.array_equal(target, self._target_shown):
            return
        floor_y = self._floor_y
        self._target.position = (float(target[0]), floor_y + 0.005, float(target[2]))
        goal = self.scene.get_handle_by_name("/target/goal")
        stem = self.scene.get_handle_by_name("/target/stem")
        h = float(target[1]) - floor_y
        if goal is not None:
            goal.position = (0.0, h, 0.0)
        if isinstance(stem, viser.LineSegmentsHandle):
            stem.points = np.array([[[0.0, 0.0, 0.0], [0.0, h, 0.0]]], dtype=np.float32)
        self._target.visible = True
        self._target_shown = np.array(target)
