"""The emulated range sensor: beams in the body frame turned by the attitude, ranges and
their limits, noise and dropouts, the scan spread over the loop's ticks, [sensor]."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigError, ConfigFile
from common.maths.quaternion import from_axis_angle
from common.models.state import make_state
from common.world.sensor import PRESETS, RangeSensor, SensorConfig
from common.world.world import Obstacle, World

ROOM = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 3.0]))
EMPTY = World.empty(*ROOM)


def test_the_presets_have_their_beams() -> None:
    lidar, scan2d, ranger = (RangeSensor(PRESETS[n], EMPTY)
                             for n in ("lidar16", "scan2d", "multiranger"))
    assert lidar.rays_per_scan == 16 * 180
    el = np.degrees(np.arcsin(lidar.beams[:, 2]))
    assert el.min() == pytest.approx(-15.0) and el.max() == pytest.approx(15.0)
    assert len(np.unique(el.round(6))) == 16
    assert scan2d.rays_per_scan == 360 + 2 + 24
    # the down cone: rings of 8 at 20°, 40° and 70° from −z, the 40° ring turned half a
    # step (16 azimuths in all), the 70° one 20° below the horizontal
    cone = scan2d.beams[scan2d.beams[:, 2] < -0.05]
    off = np.degrees(np.arccos(-cone[:, 2]))
    assert sorted(np.unique(off.round(4))) == pytest.approx([0.0, 20.0, 40.0, 70.0])
    ring = cone[off > 1.0]
    assert len(ring) == 24 and len(np.unique(np.arctan2(ring[:, 1], ring[:, 0]).round(6))) == 16
    assert (scan2d.limits[scan2d.beams[:, 2] < -0.05] == 4.0).all()
    assert ranger.rays_per_scan == 5 and ranger.limits.max() == 4.0
    for s in (lidar, scan2d, ranger):
        np.testing.assert_allclose(np.linalg.norm(s.beams, axis=1), 1.0)


def test_the_multiranger_sees_the_walls_and_the_ceiling_turned_with_the_yaw() -> None:
    s = RangeSensor(replace(PRESETS["multiranger"], noise_std_m=0.0),
                    World.empty([-4, -3, 0], [4, 3, 3]))
    x = make_state((1.0, 0.5, 1.0))
    r = s.scan(x).ranges_m  # front, back, left, right, up (a 4 m limit)
    np.testing.assert_allclose(r, [3.0, math.inf, 2.5, 3.5, 2.0])
    x[6:10] = from_axis_angle([0, 0, 1], math.pi / 2)  # nose to +y: front sees y = 3
    r = s.scan(x).ranges_m
    np.testing.assert_allclose(r, [2.5, 3.5, math.inf, 3.0, 2.0], atol=1e-9)


def test_a_tilt_turns_the_beams_and_the_scan_records_where_each_pointed() -> None:
    w = World.of("t", (Obstacle("box", (2.0, 0.0, 1.5), size=(0.2, 4.0, 3.0)),), *ROOM)
    spec = replace(PRESETS["scan2d"], noise_std_m=0.0)
    s = RangeSensor(spec, w)
    x = make_state((0.0, 0.0, 1.5))
    x[6:10] = from_axis_angle([0, 1, 0], math.radians(20))  # pitch nose down 20°
    sc = s.scan(x)
    front = int(np.argmax(sc.beams_body[:, 0]))
    assert sc.ranges_m[front] == pytest.approx(1.9 / math.cos(math.radians(20)))
    assert sc.directions_r[front][2] == pytest.approx(-math.sin(math.radians(20)))
    pts = sc.points_r()
    assert len(pts) == sc.valid.sum() and np.all(pts[:, 2] >= -1e-9)


def test_noise_dropout_and_the_range_limits() -> None:
    w = World.of("t", (Obstacle("cylinder", (0.12, 0.0, 1.0), radius=0.05, height=2.0),),
                 *ROOM)
    base = PRESETS["scan2d"]
    spec = replace(base, noise_std_m=0.05, dropout=0.2, range_max_m=3.5)
    s = RangeSensor(spec, w, seed=1)
    x = make_state((0.0, 0.5, 1.0))
    sc = [s.scan(x) for _ in range(50)]
    r = np.stack([c.ranges_m for c in sc])
    assert 0.17 < np.isnan(r).mean() < 0.23  # the dropouts
    still = RangeSensor(replace(base, noise_std_m=0.0, range_max_m=3.5), w)
    clean = still.scan(x).ranges_m
    both = np.isfinite(r) & np.isfinite(clean)
    err = r[both] - np.broadcast_to(clean, r.shape)[both]
    assert abs(err.mean()) < 0.005 and 0.045 < err.std() < 0.055
    assert np.isinf(clean).any()  # beyond 3.5 m: no return
    # the up and down rangers keep their own 4 m limit: the floor 1 m below is seen
    vertical = np.abs(still.beams[:, 2]) > 0.99
    assert vertical.sum() == 2 and np.isfinite(clean[vertical]).all()
    near = RangeSensor(replace(base, range_min_m=0.5), w)
    assert np.isnan(near.scan(make_state((0.0, 0.0, 1.0))).ranges_m).any()  # the pole


def test_a_scan_spread_over_the_ticks_equals_one_taken_at_once_when_still() -> None:
    spec = replace(PRESETS["lidar16"], noise_std_m=0.0)
    w = World.of("t", (Obstacle("box", (2.0, 1.0, 1.0), size=(1.0, 1.0, 2.0), yaw_deg=15),),
                 *ROOM)
    x = make_state((0.0, 0.0, 1.2))
    whole = RangeSensor(spec, w).scan(x)
    s = RangeSensor(spec, w)
    done, casts = [], 0
    for k in range(1, 60):
        before = s._done
        out = s.advance(k * 0.002, x)
        casts += s._done != before
        if out is not None:
            done.append(out)
    assert len(done) == 1 and casts >= 45  # ~58 rays a tick at 500 Hz, not all at once
    sc = done[0]
    np.testing.assert_allclose(sc.ranges_m, whole.ranges_m)
    assert np.all(np.diff(sc.t_s) >= 0) and sc.t_s[-1] - sc.t_s[0] == pytest.approx(0.1, abs=3e-3)
    assert s.stats.scans == 1 and s.stats.rays == 2880


def test_a_moving_drone_scans_each_beam_from_where_it_was() -> None:
    s = RangeSensor(PRESETS["scan2d"], EMPTY)
    for k in range(1, 60):
        x = make_state((0.02 * k, 0.0, 1.0))
        out = s.advance(k * 0.002, x)
        if out is not None:
            break
    assert out is not None
    assert out.origins_r[0, 0] < out.origins_r[-1, 0]  # the drone moved during the scan
    k_of = np.rint(out.t_s / 0.002)
    np.testing.assert_allclose(out.origins_r[:, 0], 0.02 * k_of)


def test_the_sensor_section_adjusts_a_preset_and_is_checked() -> None:
    def read(**kv: object) -> SensorConfig:
        sets = [f"sensor.{k}={v!r}".replace("'", '"') for k, v in kv.items()]
        cf = ConfigFile.from_dict({}, "c.toml").with_overrides(sets)
        return SensorConfig.from_section(cf.section("sensor", required=False))

    assert read().preset == "auto"  # resolved against the world (tests/slave/test_world_auto.py)
    assert read().resolved(world_file=False).spec() is None
    assert read().resolved(world_file=True).spec() == PRESETS["scan2d"]
    assert read(preset="off").resolved(world_file=True).spec() is None
    with pytest.raises(RuntimeError, match="auto"):
        read().spec()
    s = read(preset="lidar16", rate_hz=5.0, range_max_m=8.0).spec()
    assert s is not None and s.rate_hz == 5.0 and s.range_max_m == 8.0
    assert s.noise_std_m == PRESETS["lidar16"].noise_std_m
    with pytest.raises(ConfigError, match=r"sensor.preset .*lidar32"):
        read(preset="lidar32")
    with pytest.raises(ConfigError, match=r"sensor.rate_hz must be > 0"):
        read(preset="scan2d", rate_hz=0.0)
    with pytest.raises(ValueError, match="range_min_m"):
        read(preset="multiranger", range_min_m=5.0).spec()
