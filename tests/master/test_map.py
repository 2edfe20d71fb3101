"""The master's map: scans from a source into the grid, draws at a bounded rate and only
what changed, the flight log's /map/delta and the replay's map at a chosen time."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigFile
from common.control.workspace import Workspace
from common.models.state import make_state
from common.world.occupancy import OCCUPIED
from common.world.sensor import PRESETS, RangeSensor, Scan
from common.world.world import World
from master.map import MapConfig, MapOwner, build_map_owner, room_r
from master.record import map_log
from master.record.recorder import FlightRecorder, read_log
from master.record.replay import FlightLog, ReplayPlayer
from master.training import TrainingSession
from master.ui.map_view import TILE_VOXELS

CF = ConfigFile.load("configs/default.toml")
WS = Workspace.from_section(CF.section("workspace"))
LO, HI = room_r(WS)
WORLD = World.load("configs/worlds/warehouse.toml", LO, HI)


class Source:
    """A scan source: what was put in since the last call."""

    def __init__(self) -> None:
        self.pending: list[Scan] = []
        self.calls = 0

    def __call__(self) -> list[Scan]:
        self.calls += 1
        out, self.pending = self.pending, []
        return out


SCAN2D_BEAMS = len(PRESETS["scan2d"].beams()[0])


def scan_at(x: float, y: float, yaw: float = 0.0, preset: str = "scan2d") -> Scan:
    s = RangeSensor(PRESETS[preset], WORLD)
    return s.scan(make_state((x, y, 1.2), attitude=(math.cos(yaw / 2), 0.0, 0.0,
                                                     math.sin(yaw / 2))))


def test_the_room_in_r_is_the_workspace_mapped_by_q_r_from_v() -> None:
    assert LO.tolist() == [-4.0, -4.0, 0.0] and HI.tolist() == [4.0, 4.0, 3.0]


def test_the_owner_inserts_what_the_source_has_and_nothing_else() -> None:
    src = Source()
    owner = MapOwner(MapConfig(), WS, src)
    for k in range(100):
        assert owner.tick(0.01 * k) == 0
    assert src.calls == 100 and owner.scans == 0 and owner.map.counts()["occupied"] == 0
    assert owner.draw(1.0) is None and owner.record(1.0) is None  # no map yet
    src.pending = [scan_at(0.0, 0.0), scan_at(0.5, 0.0)]
    assert owner.tick(1.01) == 1 and owner.waiting == 1  # one insert a tick
    assert owner.tick(1.02) == 1 and owner.waiting == 0 and owner.tick(1.03) == 0
    s = owner.summary()
    assert s["scans"] == 2 and s["beams"] == 2 * SCAN2D_BEAMS and s["occupied"] > 100
    assert s["insert_ms_p50"] > 0 and s["insert_ms_max"] >= s["insert_ms_p50"]


def test_a_burst_waits_its_turn_and_a_backlog_beyond_its_bound_drops_the_oldest() -> None:
    from master.map import BACKLOG_SCANS

    src = Source()
    owner = MapOwner(MapConfig(), WS, src)
    first = scan_at(0.0, 0.0)
    src.pending = [first] * (BACKLOG_SCANS + 5)
    owner.tick(0.0)
    assert owner.scans_dropped == 5 and owner.waiting == BACKLOG_SCANS - 1
    while owner.tick(0.0):
        pass
    assert owner.scans == BACKLOG_SCANS and owner.summary()["scans_dropped"] == 5


def test_the_page_gets_at_most_draw_hz_and_only_the_tiles_that_changed() -> None:
    src = Source()
    owner = MapOwner(MapConfig(draw_hz=2.0), WS, src)
    src.pending = [scan_at(0.0, 0.0)]
    owner.tick(0.0)
    first = owner.draw(0.0)
    assert first is not None and first.raster is not None
    drawn = sum(len(p) for p, _ in first.tiles.values())
    assert drawn == owner.map.counts()["occupied"] - _floor_and_ceiling(owner)
    before = drawn_voxels(owner)
    src.pending = [scan_at(-2.5, 2.5)]  # a corner the first scan did not see all of
    owner.tick(0.1)
    assert owner.draw(0.1) is None and owner.draw(0.45) is None  # 2 Hz: not before 0.5 s
    second = owner.draw(0.5)
    changed = changed_tiles(before, drawn_voxels(owner))
    assert second is not None and 0 < len(changed) < len(first.tiles)
    assert set(second.tiles) == changed  # exactly the tiles whose drawn voxels changed
    before = drawn_voxels(owner)
    for _ in range(3):  # misses of the first scan's hits: some turn free
        src.pending = [scan_at(-2.5, 2.5)]
        owner.tick(0.6)
    again = owner.draw(1.0)
    assert again is not None and set(again.tiles) == changed_tiles(before, drawn_voxels(owner))
    assert owner.draw(5.0) is None  # nothing received since: nothing sent


def drawn_voxels(owner: MapOwner) -> np.ndarray:
    return (owner.map.state_grid() == OCCUPIED)[:, :, owner.painter.layers]


def changed_tiles(a: np.ndarray, b: np.ndarray) -> set[tuple[int, int]]:
    cols = (a != b).any(axis=2)
    return {(int(i) // TILE_VOXELS, int(j) // TILE_VOXELS) for i, j in np.argwhere(cols)}


def _floor_and_ceiling(owner: MapOwner) -> int:
    g = owner.map.state_grid() == OCCUPIED
    lay = owner.painter.layers
    return int(g.sum() - g[:, :, lay].sum())


def test_by_age_a_tile_is_sent_again_only_when_a_colour_step_changes() -> None:
    src = Source()
    owner = MapOwner(MapConfig(draw_hz=2.0, color_by="age", age_full_s=30.0), WS, src)
    src.pending = [replace(scan_at(0.0, 0.0), t_s=np.full(SCAN2D_BEAMS, 35_000.0))]  # another clock
    owner.tick(0.0)  # the age counts on the session's clock, from this insert
    first = owner.draw(0.0)
    assert first is not None
    fresh = np.concatenate([c for _, c in first.tiles.values()])
    assert (fresh == fresh[0]).all()  # all just seen: the fresh colour
    assert owner.draw(1.0) is None  # 1 s later: still the same step
    later = owner.draw(10.0)  # 10 s: one step older (30 s over 4 steps)
    assert later is not None and set(later.tiles) == set(first.tiles)
    assert not np.array_equal(np.concatenate([c for _, c in later.tiles.values()]), fresh)


def test_the_map_is_recorded_and_replayed_as_it_was_at_the_chosen_time(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Session → FlightRecorder → MCAP → FlightLog → ReplayPlayer → the page's draws."""
    monkeypatch.setattr(map_log, "KEYFRAME_S", 2.5)  # a keyframe in a short log
    path = tmp_path / "map.mcap"
    rec = FlightRecorder(path, metadata={"config": "configs/default.toml", "overrides": "[]"})
    src = Source()
    clock = type("Clock", (), {"t": 0.0, "__call__": lambda self: self.t})()
    s = TrainingSession(CF, pilot="hover", clock=clock, recorder=rec)
    s.map = MapOwner(MapConfig(), WS, src)
    s.start_recording(rec)
    kept: dict[float, np.ndarray] = {}
    poses = [(-2.0, -2.0), (0.0, 0.0), (2.0, 1.5), (-1.0, 2.5), (0.0, -3.0)]  # in free space
    for k in range(500):  # 5 s: a scan every second, the map recorded at 2 Hz
        clock.t = 0.01 * (k + 1)
        if k % 100 == 0:
            src.pending = [scan_at(*poses[k // 100], yaw=0.03 * k)]
        s.tick()
        if k % 100 == 99:
            kept[round(clock.t, 2)] = s.map.map.state_grid().copy()
    rec.close()
    rows = read_log(path)["/map/delta"]
    kinds = [r["kind"] for r in rows]
    # a keyframe first and 2.5 s later, a delta after each later scan, nothing in between
    assert kinds == ["key", "delta", "delta", "key", "delta", "delta"]
    f = FlightLog(path)
    for t, want in sorted(kept.items(), reverse=True):  # backwards seeks too
        at = f.map.states_at(t)
        assert at is not None
        np.testing.assert_array_equal(at[0], want)
    assert f.map.states_at(0.0) is None  # before the first keyframe: no map
    page = MapPage()
    player = ReplayPlayer(f, page, start_s=f.t0, playing=False)
    player.step(0.0)
    player.seek(4.95)
    player.step(0.1)
    assert page.tiles_now() == _tiles_of(kept[max(kept)], s.map)
    player.seek(0.9)  # back, before the second scan
    player.step(0.2)
    assert page.tiles_now() == _tiles_of(kept[1.0], s.map)


class MapPage:
    config = type("C", (), {"error_window_s": 20.0, "render_hz": 30.0})()

    def __init__(self) -> None:
        self.tiles: dict[tuple[int, int], int] = {}

    def publish(self, snap: object) -> None:
        pass

    def replace_history(self, h: object) -> None:
        pass

    def publish_map(self, update: object) -> None:
        if update is None:
            self.tiles.clear()
            return
        for k, (p, _) in update.tiles.items():  # type: ignore[attr-defined]
            self.tiles[k] = len(p)

    def tiles_now(self) -> dict[tuple[int, int], int]:
        return {k: n for k, n in self.tiles.items() if n}


def _tiles_of(states: np.ndarray, owner: MapOwner) -> dict[tuple[int, int], int]:
    occ = (states == OCCUPIED)[:, :, owner.painter.layers]
    out: dict[tuple[int, int], int] = {}
    for i, j, _ in np.argwhere(occ):
        k = (int(i) // TILE_VOXELS, int(j) // TILE_VOXELS)
        out[k] = out.get(k, 0) + 1
    return out


def test_the_map_drains_the_links_scans_and_a_bad_map_section_is_refused() -> None:
    src = Source()
    owner = build_map_owner(CF, type("L", (), {"drain_scans": lambda self: src()})())
    assert owner.tick(0.0) == 0 and src.calls == 1
    src.pending = [scan_at(0.0, 0.0)]
    assert owner.tick(0.01) == 1 and owner.scans == 1
    with pytest.raises(ValueError, match="max_voxels"):
        MapOwner(MapConfig(occupancy=replace(MapConfig().occupancy, max_voxels=1000)), WS,
                 Source())
