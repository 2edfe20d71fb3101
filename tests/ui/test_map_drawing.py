"""The occupancy map on the page: a point cloud per tile in the 3D scene (seen by every
camera, first person included), the top views' unknown / free / occupied floor plan, the
updates merged so none is lost. The page runs in this process (a real viser server on
127.0.0.1, no browser)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import viser

from common.config import ConfigFile
from common.control.workspace import Workspace
from common.models.state import make_state
from common.world.sensor import PRESETS, RangeSensor, Scan
from common.world.world import World
from master.map import MapConfig, MapOwner, room_r
from master.ui import CommandQueue, OperatorUI, UiConfig, UiSnapshot
from master.ui.map_view import MapDraw
from master.ui.page import OperatorPage
from master.ui.topview import (
    FLOOR_RGB,
    MAP_OCCUPIED_RGB,
    TopViewScene,
    TopViewWindow,
    render_top_view,
)

CF = ConfigFile.load("configs/default.toml")
WS = Workspace.from_section(CF.section("workspace"))
WORLD = World.load("configs/worlds/pillars.toml", *room_r(WS))


def scans(*poses: tuple[float, float]) -> list[Scan]:
    s = RangeSensor(PRESETS["scan2d"], WORLD)
    return [s.scan(make_state((x, y, 1.0))) for x, y in poses]


def owner_with(*poses: tuple[float, float]) -> MapOwner:
    pending = scans(*poses)

    def source() -> list[Scan]:
        out = pending.copy()
        pending.clear()
        return out

    o = MapOwner(MapConfig(), WS, source)
    o.tick(0.0)
    return o


@pytest.fixture
def page() -> OperatorPage:
    front = OperatorUI(UiConfig(port=0, render_hz=60.0, image_hz=20.0, separate_process=False),
                       WS, CommandQueue())
    front.start()
    yield front.page
    front.stop()


def wait_for(cond: object, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:  # type: ignore[operator]
        time.sleep(0.01)


def test_the_occupied_voxels_are_point_clouds_per_tile_in_the_scene(page: OperatorPage) -> None:
    owner = owner_with((0.0, 0.0))
    first = owner.draw(0.0)
    assert first is not None
    page.publish(UiSnapshot(t_s=0.0, virtual_position=[0.0, 1.0, 0.0]))
    page.publish_map(first)
    wait_for(lambda: page.map_shown is not None)
    tiles = page.panels.view3d.map_tiles
    assert set(tiles) == {k for k, (p, _) in first.tiles.items() if len(p)}
    scene = page.server.scene
    for (a, b), h in tiles.items():
        node = scene.get_handle_by_name(f"/map/tile_{a}_{b}")
        assert isinstance(node, viser.PointCloudHandle) and node is h
        np.testing.assert_array_equal(node.points, first.tiles[(a, b)][0])
        assert node.point_size == pytest.approx(0.1)
    # in V: the pillars (z up in R) stand along y; every point is inside the room
    pts = np.concatenate([h.points for h in tiles.values()])
    lo, hi = WS.room.lo, WS.room.hi
    assert np.all(pts >= lo - 0.1) and np.all(pts <= hi + 0.1)


def test_updates_not_drawn_yet_are_merged_and_an_emptied_tile_is_removed(
        page: OperatorPage) -> None:
    owner = owner_with((0.0, 0.0))
    first = owner.draw(0.0)
    assert first is not None
    key = next(iter(first.tiles))
    empty = MapDraw(0.5, first.geometry, {key: (np.zeros((0, 3), np.float32),
                                               np.zeros((0, 3), np.uint8))}, first.raster)
    page.publish_map(first)
    page.publish_map(empty)   # before the render thread took the first: merged
    page.publish(UiSnapshot(t_s=0.0, virtual_position=[0.0, 1.0, 0.0]))
    wait_for(lambda: page.map_shown is not None)
    tiles = page.panels.view3d.map_tiles
    assert key not in tiles and len(tiles) == len([1 for p, _ in first.tiles.values()
                                                   if len(p)]) - 1
    assert page.server.scene.get_handle_by_name(f"/map/tile_{key[0]}_{key[1]}") is None


def test_the_top_views_show_unknown_free_and_occupied_differently() -> None:
    owner = owner_with((0.0, 0.0))
    upd = owner.draw(0.0)
    assert upd is not None and upd.raster is not None
    window = TopViewWindow.fitting(WS.room, 240)
    g = upd.geometry
    base = TopViewScene(np.array([0.0, 1.0, 0.0]))
    without = render_top_view(window, WS, base)
    scene = TopViewScene(np.array([0.0, 1.0, 0.0]), map_raster=upd.raster, map_lo_r=g.lo_r,
                         map_resolution_m=g.resolution_m)
    img = render_top_view(window, WS, scene)

    def pixel(x_r: float, y_r: float) -> np.ndarray:
        r, c = window.pixel_index([y_r, 0.0, x_r])  # V = (y_r, z_r, x_r)
        return img[r, c].astype(int)

    # free: a scan2d in the horizontal plane sees the floor plan around it, 1 m away
    assert upd.raster[g_index(g, 1.05, 0.55)] == 1
    np.testing.assert_array_equal(pixel(1.05, 0.55), FLOOR_RGB)
    # occupied: the pillar at (2, 0) (0.3 m across), its near face at x = 1.85
    assert upd.raster[g_index(g, 1.88, 0.02)] == 2
    assert np.abs(pixel(1.88, 0.02) - np.asarray(MAP_OCCUPIED_RGB)).max() < 40
    # unknown: behind the pillar, where no beam went; hatched grey, not the floor
    assert upd.raster[g_index(g, 3.5, 0.02)] == 0
    behind = img[_pixels_around(window, 3.5, 0.02)]
    assert np.all(behind.astype(int).sum(axis=-1) < sum(FLOOR_RGB) - 60)
    assert len(np.unique(behind.reshape(-1, 3), axis=0)) >= 2  # hatched: two tones
    assert not np.array_equal(img, without)


def g_index(g: object, x_r: float, y_r: float) -> tuple[int, int]:
    lo, res = g.lo_r, g.resolution_m  # type: ignore[attr-defined]
    return math.floor((x_r - lo[0]) / res), math.floor((y_r - lo[1]) / res)


def _pixels_around(window: TopViewWindow, x_r: float, y_r: float) -> tuple[slice, slice]:
    r, c = window.pixel_index([y_r, 0.0, x_r])
    return slice(r - 2, r + 3), slice(c - 2, c + 3)


def test_the_top_views_show_the_map_around_the_drones_height() -> None:
    """A column free only above a shelf (the beams crossed the air over it) is unknown at
    the flying height, and occupied where the shelf's face was seen at that height."""
    from master.map import MapPainter
    from master.ui.map_view import MapGeometry

    g = MapGeometry((0.0, 0.0, -0.1), 0.1, (4, 1, 32), 0.0, 3.0)
    states = np.zeros(g.shape, np.uint8)
    states[0, 0, 24:30] = 1   # column 0: free above 2.3 m only
    states[1, 0, 11:14] = 2   # column 1: a face seen at 1.0-1.3 m
    states[1, 0, 24:30] = 1
    states[2, 0, 5:30] = 1    # column 2: free at every height
    p = MapPainter(g, top_band_m=0.5)
    at_1_2 = p.paint(0.0, states, np.zeros(g.shape, np.float32), height_m=1.2)
    assert at_1_2 is not None and at_1_2.raster is not None
    assert at_1_2.raster[:, 0].tolist() == [0, 2, 1, 0]
    at_2_6 = p.paint(1.0, states, np.zeros(g.shape, np.float32), height_m=2.6)
    assert at_2_6 is not None and at_2_6.raster is not None  # the band moved: sent again
    assert at_2_6.raster[:, 0].tolist() == [1, 1, 1, 0]
    assert at_2_6.tiles == {}  # no voxel changed: no tile re-sent
    everything = MapPainter(g).paint(0.0, states, np.zeros(g.shape, np.float32))
    assert everything is not None and everything.raster is not None
    assert everything.raster[:, 0].tolist() == [1, 2, 1, 0]  # no height: every layer
