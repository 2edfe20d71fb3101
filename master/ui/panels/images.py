"""(B) The top view following the drone and (C) the fixed top view of the workspace,
drawn as images by :mod:`master.ui.topview` (at ``image_hz``, on the render thread)."""

from __future__ import annotations

import numpy as np
import viser

from common.control.workspace import Workspace
from common.maths.quaternion import Array
from master.ui.config import UiConfig
from master.ui.history import Trail
from master.ui.map_view import MapDraw
from master.ui.snapshot import UiSnapshot
from master.ui.topview import TopViewScene, TopViewWindow, render_background, render_top_view


class TopViewImages:
    """The two top-view images, built in the current GUI container."""

    def __init__(self, gui: viser.GuiApi, config: UiConfig, workspace: Workspace) -> None:
        self.config = config
        self.workspace = workspace
        n = config.image_px
        self._fixed_window = TopViewWindow.fitting(workspace.room, n)
        self._fixed_bg = render_background(self._fixed_window, workspace)
        blank = np.full((n, n, 3), 240, dtype=np.uint8)
        self._follow = gui.add_image(
            blank, label="(B) Top view following the drone", format="jpeg", jpeg_quality=85)
        self._fixed = gui.add_image(
            blank, label="(C) Top view of the workspace", format="jpeg", jpeg_quality=85)

    def draw(self, snap: UiSnapshot, trails: tuple[Trail, Trail] | None, target: Array | None,
             show_predicted: bool, occupancy: MapDraw | None = None) -> None:
        """Both views of ``snap``, with the (virtual, phantom) ``trails`` (None: hidden),
        the click-to-fly ``target``, when ``show_predicted`` the predicted phantom, and
        the floor plan of the ``occupancy`` map's latest draw (None: no map)."""
        tv, tp = (None, None) if trails is None else trails
        scene = TopViewScene(
            snap.virtual_position, snap.virtual_attitude, snap.phantom_position,
            snap.phantom_attitude,
            tv.points() if tv is not None and len(tv) > 1 else None,
            tp.points() if tp is not None and len(tp) > 1 else None,
            snap.reference_path, target,
            snap.predicted_position if show_predicted else None,
            *(() if occupancy is None or occupancy.raster is None else (
                occupancy.raster, occupancy.geometry.lo_r, occupancy.geometry.resolution_m)))
        follow = TopViewWindow.following(snap.virtual_position, self.config.follow_span_m,
                                         self.config.image_px)
        self._follow.image = render_top_view(follow, self.workspace, scene)
        self._fixed.image = render_top_view(self._fixed_window, self.workspace, scene,
                                            self._fixed_bg)
