"""The occupancy map: the DDA walk, the log-odds update and its clamping, unknown vs free
vs occupied, beams without a return, the map against the world, the memory bound."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.models.state import make_state
from common.world.map_truth import map_accuracy
from common.world.occupancy import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyConfig,
    OccupancyMap,
    logodds,
    ray_voxels,
)
from common.world.sensor import PRESETS, RangeSensor, Scan
from common.world.world import World

ROOM = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0]))


def beams(origins: Sequence[tuple[float, float, float]],
          dirs: Sequence[tuple[float, float, float]], ranges: Sequence[float]) -> Scan:
    o = np.asarray(origins, float)
    d = np.asarray(dirs, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = len(ranges)
    return Scan(0, np.zeros(n), o, d, d, np.asarray(ranges, float))


def crossed_by_brute_force(o: np.ndarray, d: np.ndarray, length: float, lo: np.ndarray,
                           shape: np.ndarray, res: float) -> set[tuple[int, int, int]]:
    """Every voxel whose interior the segment crosses (a slab test per voxel)."""
    e = o + length * d
    a = np.floor((np.minimum(o, e) - lo) / res).astype(int) - 1
    b = np.floor((np.maximum(o, e) - lo) / res).astype(int) + 1
    a, b = np.maximum(a, 0), np.minimum(b, shape - 1)
    out = set()
    for i in range(a[0], b[0] + 1):
        for j in range(a[1], b[1] + 1):
            for k in range(a[2], b[2] + 1):
                vlo = lo + np.array([i, j, k]) * res
                t0, t1 = 0.0, length
                for ax in range(3):
                    if d[ax] == 0.0:
                        if not vlo[ax] < o[ax] < vlo[ax] + res:
                            t0, t1 = 1.0, 0.0
                        continue
                    ta, tb = sorted(((vlo[ax] - o[ax]) / d[ax],
                                     (vlo[ax] + res - o[ax]) / d[ax]))
                    t0, t1 = max(t0, ta), min(t1, tb)
                if t1 - t0 > 1e-9:
                    out.add((i, j, k))
    return out


def test_the_dda_walks_exactly_the_voxels_a_segment_crosses() -> None:
    rng = np.random.default_rng(3)
    lo, shape, res = np.array([-1.0, -1.0, 0.0]), np.array([20, 20, 10]), 0.1
    hi = lo + shape * res
    for _ in range(60):
        o = rng.uniform(lo + 0.01, hi - 0.01)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        length = rng.uniform(0.05, 1.5)
        got = [tuple(v) for v in ray_voxels(o, d, length, lo, shape, res)]
        assert len(got) == len(set(got))  # each once, and in order: neighbours
        assert all(sum(abs(x - y) for x, y in zip(a, b, strict=True)) == 1
                   for a, b in itertools.pairwise(got))
        assert set(got) == crossed_by_brute_force(o, d, length, lo, shape, res)


def test_the_dda_on_known_rays() -> None:
    lo, shape, res = np.zeros(3), np.array([10, 10, 10]), 0.1
    along_x = ray_voxels([0.05, 0.05, 0.05], [1, 0, 0], 0.3, lo, shape, res)
    assert along_x.tolist() == [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]
    down = ray_voxels([0.35, 0.45, 0.95], [0, 0, -1], 0.5, lo, shape, res)
    assert down.tolist() == [[3, 4, 9], [3, 4, 8], [3, 4, 7], [3, 4, 6], [3, 4, 5], [3, 4, 4]]
    # slope 2 in x-y from (0.01, 0.01) to (0.21, 0.41): it crosses y = 0.1 at x = 0.055,
    # x = 0.1 at y = 0.19, y = 0.2 and 0.3 at x = 0.105 and 0.155, x = 0.2 at y = 0.39,
    # y = 0.4 at x = 0.205
    d = np.array([1.0, 2.0, 0.0]) / math.sqrt(5.0)
    diag = ray_voxels([0.01, 0.01, 0.05], d, 0.2 * math.sqrt(5.0), lo, shape, res)
    assert diag.tolist() == [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 2, 0], [1, 3, 0],
                             [2, 3, 0], [2, 4, 0]]
    # a segment leaving the grid stops at its face; one that starts outside enters it
    out = ray_voxels([0.95, 0.05, 0.05], [1, 0, 0], 5.0, lo, shape, res)
    assert out.tolist() == [[9, 0, 0]]
    enter = ray_voxels([-0.5, 0.05, 0.05], [1, 0, 0], 0.75, lo, shape, res)
    assert enter.tolist() == [[0, 0, 0], [1, 0, 0], [2, 0, 0]]


def test_a_return_makes_its_end_occupied_and_the_ray_free_the_rest_unknown() -> None:
    m = OccupancyMap(np.zeros(3), np.ones(3))
    m.insert(beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [0.5]))  # ends in voxel x = 5
    states = m.state_at([[x + 0.05, 0.55, 0.55] for x in np.arange(0.0, 1.0, 0.1)])
    assert states.tolist() == [FREE] * 5 + [OCCUPIED] + [UNKNOWN] * 4
    assert m.state_at([[0.55, 0.25, 0.55]]).tolist() == [UNKNOWN]  # beside the ray
    assert m.counts() == {"free": 5, "occupied": 1, "unknown": 1000 - 6}
    np.testing.assert_allclose(m.occupied_centers(), [[0.55, 0.55, 0.55]])
    assert len(m.free_centers()) == 5


def test_the_log_odds_add_per_scan_and_clamp() -> None:
    cfg = OccupancyConfig()
    m = OccupancyMap(np.zeros(3), np.ones(3), cfg)
    hit = beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [0.5])
    m.insert(hit)
    p = m.probability_grid()
    assert p[5, 5, 5] == pytest.approx(cfg.prob_hit, abs=1e-6)
    assert p[2, 5, 5] == pytest.approx(cfg.prob_miss, abs=1e-6)
    for _ in range(30):
        m.insert(hit)
    p = m.probability_grid()
    assert p[5, 5, 5] == pytest.approx(cfg.clamp_max, abs=1e-5)  # clamped, not 1
    assert p[2, 5, 5] == pytest.approx(cfg.clamp_min, abs=1e-5)
    # a clamped cell comes back: the hits needed to turn a free cell occupied
    through = beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [0.25])  # ends in voxel x = 2
    n = 0
    while m.state_at([[0.25, 0.55, 0.55]])[0] != OCCUPIED:
        m.insert(through)
        n += 1
    assert n == math.floor((cfg.l_occ - cfg.l_min) / cfg.l_hit) + 1
    assert m.state_at([[0.55, 0.55, 0.55]])[0] == OCCUPIED  # beyond the new end: untouched


def test_one_scan_updates_a_voxel_once_and_occupied_wins() -> None:
    cfg = OccupancyConfig()
    m = OccupancyMap(np.zeros(3), np.ones(3), cfg)
    # ten beams from one origin through the same first voxels; one ends where another passes
    d = [(1, 0.01 * i, 0) for i in range(10)]
    m.insert(beams([(0.05, 0.55, 0.55)] * 10 + [(0.05, 0.55, 0.55)], [*d, (1, 0, 0)],
                   [0.9] * 10 + [0.3]))
    p = m.probability_grid()
    assert p[0, 5, 5] == pytest.approx(cfg.prob_miss, abs=1e-6)  # once, not ten misses
    assert p[3, 5, 5] == pytest.approx(cfg.prob_hit, abs=1e-6)   # a hit beats the misses


def test_a_beam_without_a_return_carves_free_space_to_its_limit() -> None:
    cfg = OccupancyConfig(no_return_carve_m=0.42)
    m = OccupancyMap(np.zeros(3), np.ones(3), cfg)
    m.insert(beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [math.inf]))
    xs = [[x + 0.05, 0.55, 0.55] for x in np.arange(0.0, 1.0, 0.1)]
    assert m.state_at(xs).tolist() == [FREE] * 5 + [UNKNOWN] * 5  # to 0.05 + 0.42 = 0.47
    m.insert(beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [math.inf]), no_return_m=[0.82])
    assert m.state_at(xs).tolist() == [FREE] * 9 + [UNKNOWN]  # a per-beam limit
    off = OccupancyMap(np.zeros(3), np.ones(3), replace(cfg, no_return="ignore"))
    off.insert(beams([(0.05, 0.55, 0.55)], [(1, 0, 0)], [math.inf]))
    assert off.counts()["free"] == 0


def test_invalid_beams_are_ignored_and_far_returns_mark_no_end() -> None:
    m = OccupancyMap(np.zeros(3), np.ones(3), OccupancyConfig(max_range_m=0.45))
    r = m.insert(beams([(0.05, 0.55, 0.55)] * 2, [(1, 0, 0), (0, 1, 0)], [math.nan, 0.8]))
    assert r.beams == 1
    assert m.counts()["occupied"] == 0 and m.counts()["free"] == 5  # carved to 0.45, no end
    assert m.state_at([[0.05, 0.15, 0.55]])[0] == UNKNOWN  # the NaN beam left no trace


def test_the_map_matches_the_world_it_was_built_in() -> None:
    world = World.load("configs/worlds/warehouse.toml", *ROOM)
    sensor = RangeSensor(PRESETS["lidar16"], world, seed=5)
    m = OccupancyMap.for_box(*ROOM)
    scans = []
    for i, (x, y) in enumerate([(0.0, 0.0), (-1.5, -1.5), (1.5, -1.0), (-2.0, 1.0), (2.5, 2.5)]):
        yaw = 0.7 * i
        scans.append(sensor.scan(make_state((x, y, 1.2), attitude=(
            math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))), t_s=0.1 * i))
    for s in scans:
        m.insert(s)
    acc = map_accuracy(m, world, scans)
    assert acc.occupied > 2000
    assert acc.false_occupied <= 0.02, acc
    assert acc.coverage_within_voxel >= 0.90, acc
    assert acc.coverage >= 0.55, acc  # 0.64 measured (module docstring of map_truth)


def test_memory_is_bounded_by_the_box() -> None:
    m = OccupancyMap.for_box(*ROOM)
    assert tuple(m.shape) == (82, 82, 32)
    before = m.memory_bytes
    world = World.load("configs/worlds/pillars.toml", *ROOM)
    sensor = RangeSensor(PRESETS["scan2d"], world)
    for k in range(20):
        m.insert(sensor.scan(make_state((0.1 * k - 1.0, 0.3, 1.0))))
    assert m.memory_bytes == before <= 17 * 82 * 82 * 32
    with pytest.raises(ValueError, match="max_voxels"):
        OccupancyMap([-50, -50, 0], [50, 50, 10])  # 1000 x 1000 x 100 voxels at 0.1 m
    # a return far outside the box is clipped to it, not grown into
    m.insert(beams([(0.0, 0.0, 1.0)], [(1, 0, 0)], [11.5]))
    assert m.memory_bytes == before


def test_the_map_section_refuses_bad_values_naming_the_key_and_the_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    def read(**kv: object) -> OccupancyConfig:
        p = tmp_path / "c.toml"
        p.write_text("[map]\n" + "".join(f"{k} = {v}\n" for k, v in kv.items()))
        return OccupancyConfig.from_section(ConfigFile.load(p).section("map"))

    assert read(resolution_m=0.2).resolution_m == 0.2
    with pytest.raises(ConfigError, match=r"map\.prob_hit must be > 0\.5.*c\.toml"):
        read(prob_hit=0.4)
    with pytest.raises(ConfigError, match=r"map\.occupied_above must lie between"):
        read(occupied_above=0.99)
    with pytest.raises(ConfigError, match=r"map\.no_return"):
        read(no_return='"sometimes"')
    assert logodds(0.5) == 0.0
