"""Offline avoidance sweep: N seeded beginners in random clutter worlds, avoidance on both sides.

``python -m lab.avoidance --pilots 1000 --out build/avoidance.json`` flies every beginner
pilot of :mod:`common.sim.beginner` (seeds ``seed … seed+N−1``) through the chain of
:mod:`lab.envelope`, each in its own random world (``configs/worlds/clutter.toml``, its
``[random]`` seed replaced by ``world_seed``, derived from the pilot seed), once per link
delay (0 and 250 ms by default), with the avoidance of the live system on both sides::

    beginner sticks ──► virtual drone (1 kHz, envelope governor braking for the box and
        for the master's map: 72 bins + up/down, common/control/obstacle_avoidance.py)
        ──► reference at 100 Hz ──► delay line ──► V→R mapping ──► the slave's box guard
        ──► the slave's avoidance (its own scan2d sensor, slave/avoidance.py: 72
            sectors, free space carved along the rays in the band, up and down from
            the last memory_s of returns)
        ──► bounded slave law + motors + quaternion model (500 Hz, 1 ms RK4)
        ──► contacts (slave/collision.py) ──► the sensor's beams (common/world/sensor.py)
        ──► scans ──► (the same delay) ──► the master's map ──► back to the virtual drone

Batched on compiled kernels (:mod:`lab.avoidance_kernels`: each a re-statement of the
live object, checked against it in tests/lab/test_avoidance_sweep.py).

**The sensor**: the real sensor model, beam by beam (``[sensor]``, ``scan2d`` unless the
config names another preset: a 360° 1° scanner at 10 Hz plus one ranger up, one down and
a down-looking cone of 24, σ 1 cm), each beam cast at the pose of its own tick, its noise from
``numpy.random.default_rng(sensor_seed)`` as :class:`~common.world.sensor.RangeSensor`.

**The master's map**: the cells an occupancy map of those scans would hold occupied —
the ``[map] resolution_m`` (0.1 m) voxel of every return of every scan, from the moment
the scan reaches the master (its completion time plus the link delay), cells within
``[master_avoidance] room_margin_m`` of the box's faces left out as the avoidance does.
Chosen over the obstacles' surfaces within the sensor's range because the live map
knows only what the beams hit (a horizontal scanner never sees the top of a box below
it), and over the real :class:`~common.world.occupancy.OccupancyMap` per flight for cost
(its carving would only free cells the beams graze; measured 98.5 % within-a-voxel
coverage and 100 % precision for ``scan2d`` in docs/world.md, so the set is the same to a
few cells). The master reads the map every ``points_period_s``, as in the live system.

Per flight (one row per pilot per delay, in ``flights``): ``seed``, ``world_seed``,
``delay_s``, ``collisions`` (contacts that began, walls and ceiling included, as
:class:`slave.collision.Contacts` counts them: the drone a sphere of ``[vehicle]
radius_m``), ``min_obstacle_distance_m`` and ``min_wall_distance_m`` (surface to
surface, every control period), ``time_within_safety_s``, the metrics of
:mod:`lab.envelope` (``max_outside_box_m``, ``max_tilt_deg``, ``min_flying_altitude_m``,
``rms_error_m``, ``max_error_m``, ``time_at_limits_s`` with the slave's ``avoidance``
and the virtual drone's ``obstacle``), ``min_virtual_obstacle_distance_m`` (where the
virtual drone flew, against the truth), ``map_points``, ``scans``, ``first_collision``
(time, position, speed, what was hit, from which side) and ``violations`` / ``inside``
(the envelope's bounds, no collision, never nearer than half ``[world]
safety_distance_m``: the checks of the real-process flights). A collision with
``[world] on_collision = "cut"`` (the default) stops the motors: the drone falls to the
floor and stays there, as the slave's crash landing.

``summary``: the counts, the collision-free fraction and the fraction inside the bounds
(overall and per delay), percentiles of every metric per delay, the worst flights, the
colliding flights with what they hit, and the wall time. ``--fig`` draws the histograms.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.config import ConfigError, ConfigFile
from common.config.paths import config_dir
from common.control.box_guard import GUARD_BOX, GUARD_SPEED, distance_outside, guard_reference
from common.control.envelope_governor import LIMITS, Walls, pack_governor
from common.control.obstacle_avoidance import ObstacleAvoidance, ObstacleAvoidanceConfig
from common.maths.delay_line import DelayLine, delay_steps
from common.maths.frames import vector_r_to_v, vector_v_to_r
from common.models.state import POS, QUAT, REFERENCE, VEL
from common.rounding import rounded
from common.sim.beginner import ALL_FOUR, ROLL_PITCH_ONLY, BeginnerBatch
from common.world.occupancy import OccupancyConfig
from common.world.sensor import SensorConfig, SensorSpec
from common.world.world import World, resolve_world_path
from lab.batches import fly_batches
from lab.envelope import (
    Plant,
    SweepConfig,
    _percentiles,
    _whole,
    add_sweep_arguments,
    histogram_panels,
    save_figure,
    workspace_box_r,
    worst_flights,
)
from slave.avoidance import AvoidanceConfig, ObstacleBins
from slave.world import WorldConfig

log = logging.getLogger(__name__)

SIDES = ("both", "master", "slave", "off")
"""Which avoidance flies: both sides (the live system), one of them, or none."""
DEFAULT_WORLD = "worlds/clutter.toml"
DEFAULT_SENSOR = "scan2d"
WORLD_STREAM, SENSOR_STREAM = 0, 1
#: the metrics of a row, in table order (the minima: low tail first)
METRICS = ("collisions", "min_obstacle_distance_m", "min_wall_distance_m",
           "min_virtual_obstacle_distance_m", "max_outside_box_m", "max_tilt_deg",
           "min_flying_altitude_m", "rms_error_m", "max_error_m", "time_within_safety_s")
LOW = frozenset({"min_obstacle_distance_m", "min_wall_distance_m",
                 "min_virtual_obstacle_distance_m", "min_flying_altitude_m"})
VIOLATIONS = ("outside_box", "tilt", "floor", "collision", "too_close")


def derived_seed(seed: int, stream: int) -> int:
    """A 32-bit seed for ``stream`` (0: the world, 1: the sensor's noise) of pilot
    ``seed``: ``numpy.random.SeedSequence(seed, spawn_key=(stream,))``, so the worlds do
    not repeat the pilots' own streams and every pilot has its own."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(stream),))
    return int(ss.generate_state(1, np.uint32)[0])


def world_seed_of(seed: int) -> int:
    """The ``[random]`` seed of pilot ``seed``'s world."""
    return derived_seed(seed, WORLD_STREAM)


def sensor_seed_of(seed: int) -> int:
    """The seed of pilot ``seed``'s sensor noise and dropouts."""
    return derived_seed(seed, SENSOR_STREAM)


@dataclass(frozen=True)
class AvoidanceSweepConfig(SweepConfig):
    """One sweep (:class:`lab.envelope.SweepConfig`, its checks) with its world file's
    avoidance sides, 60 s flights and batches of 25 by default."""

    duration_s: float = 60.0
    batch: int = 25
    sides: str = "both"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sides not in SIDES:
            raise ValueError(f"--avoidance must be one of {', '.join(SIDES)}, got "
                             f"{self.sides!r}")

    @property
    def master_on(self) -> bool:
        return self.sides in ("both", "master")

    @property
    def slave_on(self) -> bool:
        return self.sides in ("both", "slave")


@dataclass(frozen=True)
class Remote:
    """What the config file says about the remote site and both sides' avoidance."""

    world_path: Path
    world: WorldConfig
    sensor: SensorSpec
    sensor_seed: int
    slave_avoidance: AvoidanceConfig
    master_avoidance: ObstacleAvoidanceConfig
    map_resolution_m: float
    radius_m: float

    @classmethod
    def from_config(cls, cf: ConfigFile, world_file: str | None = None) -> Remote:
        from common.models.params import QuadParams

        p = QuadParams.from_section(cf.section("vehicle"))
        wcfg = WorldConfig.from_section(cf.section("world", required=False))
        name = world_file or wcfg.file or DEFAULT_WORLD
        path = resolve_world_path(name, config_dir())
        if not path.is_file():
            raise ValueError(f"world file not found: {name} (give a path, or a name under "
                             f"{config_dir()}, e.g. {DEFAULT_WORLD})")
        ssec = cf.section("sensor", required=False)
        scfg = SensorConfig.from_section(ssec).resolved(world_file=True)  # always a world
        if scfg.preset == "off":  # the flights' sensor (tests/support: scan2d)
            scfg = replace(scfg, preset=DEFAULT_SENSOR)
        spec = scfg.spec()
        assert spec is not None
        acfg = AvoidanceConfig.from_section(cf.section("avoidance", required=False))
        if acfg.bins < 4:
            raise ValueError(f"[avoidance] bins must be >= 4, got {acfg.bins}")
        mcfg = ObstacleAvoidanceConfig.from_section(
            cf.section("master_avoidance", required=False))
        ocfg = OccupancyConfig.from_section(cf.section("map", required=False))
        return cls(path, wcfg, spec, scfg.seed, acfg, mcfg, ocfg.resolution_m, p.radius_m)


def load_world(remote: Remote, plant: Plant, world_seed: int, climb_to_m: float) -> World:
    """Pilot's world: the world file with its ``[random]`` seed replaced, checked
    against the room and the take-off column above the start (common/world/world.py)."""
    lo, hi = workspace_box_r(plant.workspace)
    return World.load(remote.world_path, lo, hi, start=(0.0, 0.0, plant.ground_z_m),
                      climb_to_m=climb_to_m, radius_m=remote.radius_m, seed=world_seed)


def map_voxels(points_r: np.ndarray, lo_r: np.ndarray, res_m: float, shape: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(linear index, centre in R, which points) of the map's voxels holding ``points_r``
    (n, 3), as :class:`~common.world.occupancy.OccupancyMap` (``index_of``,
    ``centers_of``) grids the room from ``lo_r`` (the room less one voxel); points
    outside the grid dropped."""
    ijk = np.floor((points_r - lo_r) / res_m).astype(np.int64)
    ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
    ijk = ijk[ok]
    lin = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    return lin, lo_r + (ijk + 0.5) * res_m, ok


# --------------------------------------------------------------------------------------
# One batch of pilots
# --------------------------------------------------------------------------------------
def fly_batch(parts: tuple[Plant, Remote], cfg: AvoidanceSweepConfig, seeds: Sequence[int],
              progress: Callable[[float], None] | None = None) -> list[dict[str, Any]]:
    """Fly the pilots ``seeds`` at every delay of ``cfg``, each in its world; one row per
    (pilot, delay). ``progress(fraction)``: the share of this batch's flight time done."""
    from common.control.slave_controller import SlaveController
    from common.models.quaternion_model import QuaternionModel
    from common.models.rotors import Mixer
    from common.sim import kernels as kern
    from common.sim import virtual_kernels as vk
    from common.world.geometry import O_SIZE
    from lab import avoidance_kernels as ak

    plant, remote = parts
    p = plant.params
    B, D = len(seeds), len(cfg.delays_s)
    M = B * D                                     # rows: pilot-major, row = i·D + j
    delays = np.tile(np.asarray(cfg.delays_s, float), B)
    dt_v = plant.virtual_dt_s
    dt_link = 1.0 / cfg.link_rate_hz
    dt_c = 1.0 / plant.control_rate_hz
    v_per_link = _whole(dt_link, dt_v, "link period / virtual step")
    c_per_link = _whole(dt_link, dt_c, "link period / control period")
    sub_per_c = _whole(dt_c, plant.integrator_dt_s, "control period / RK4 substep")
    n_link = _whole(cfg.duration_s + cfg.settle_s, dt_link, "flight time / link period")
    lo_r, hi_r = workspace_box_r(plant.workspace)
    ws = plant.workspace

    # -- the worlds (one per pilot, the same for each of its delays) --------------------
    world_seeds = [world_seed_of(s) for s in seeds]
    worlds = [load_world(remote, plant, ws_, cfg.start_altitude_m) for ws_ in world_seeds]
    n_obs = max(1, max(len(w.obstacles) for w in worlds))
    OBS = np.zeros((M, n_obs, O_SIZE))
    N_OBS = np.zeros(M, np.int64)
    for i, w in enumerate(worlds):
        for j in range(D):
            OBS[i * D + j, :len(w.obstacles)] = w.packed
            N_OBS[i * D + j] = len(w.obstacles)

    # -- the virtual drones, with the master's avoidance --------------------------------
    mav = ObstacleAvoidance(remote.master_avoidance, remote.radius_m, ws)
    t_max = 4.0 * p.rotors.f_max_N
    G = np.array(pack_governor(plant.envelope, Walls.of(ws, plant.envelope.box_margin_m),
                               plant.pid_gains, t_max, plant.governor,
                               mav.governor_terms()))
    Kv = vk.pack_virtual(plant.pid_gains, p.mass_kg, p.g, t_max, ws)
    Pv = kern.pack_parameters(QuaternionModel.from_params(p, up="y"))
    work_v = vk.empty_work(M)
    start_v = 0.5 * (ws.lo + ws.hi)
    start_v[1] = ws.lo[1] + cfg.start_altitude_m
    Xv = np.zeros((M, 13))
    Xv[:, POS] = start_v
    Xv[:, 6] = 1.0
    Uv = np.zeros((M, 4))
    armed = np.ones(M, np.bool_)
    Tv = np.zeros(M)
    box_pts = np.asarray(mav.points_v, float)
    cap = 4096
    MAP = np.zeros((M, cap, 3))
    MAP[:, :len(box_pts)] = box_pts
    N_MAP = np.full(M, len(box_pts), np.int64)
    N_READ = np.zeros(M, np.int64)
    CLOCK = np.full((M, 2), -math.inf)
    mc = remote.master_avoidance
    BQ = np.zeros((M, mc.bins + 2, 3))
    NB = np.zeros(M, np.int64)
    av = np.zeros(ak.AV_SIZE)
    av[ak.AV_ON] = 1.0 if (cfg.master_on and mav.enabled) else 0.0
    av[ak.AV_BINS_PERIOD], av[ak.AV_POINTS_PERIOD] = mc.bins_period_s, mc.points_period_s
    av[ak.AV_BINS], av[ak.AV_RANGE] = mc.bins, mc.range_m
    res = remote.map_resolution_m
    map_lo = lo_r - res                           # OccupancyMap.for_box: a voxel of margin
    map_shape = np.ceil((hi_r + res - map_lo) / res - 1e-9).astype(np.int64)
    seen = np.zeros((M, int(np.prod(map_shape))), np.bool_)
    room_lo_v, room_hi_v = ws.lo + mc.room_margin_m, ws.hi - mc.room_margin_m

    # -- the real drones, their sensors and the slave's avoidance -----------------------
    start_r = vector_v_to_r(start_v)
    Xs = np.zeros((M, 13))
    Xs[:, POS] = start_r
    Xs[:, 6] = 1.0
    hover = math.sqrt(p.mass_kg * p.g / 4.0 / p.rotors.k_f)
    Ss = np.full((M, 4), hover)
    Cs = Ss.copy()
    last = np.zeros((M, 4))
    mon = kern.new_monitor(M)
    on = np.ones(M, np.bool_)
    Ps = kern.pack_parameters(QuaternionModel.from_params(p, up="z"),
                              SlaveController.from_params(p, plant.slave_gains,
                                                          plant.envelope).law,
                              Mixer(p.rotors))
    sa, spec = remote.slave_avoidance, remote.sensor
    sp = np.zeros(ak.SP_SIZE)
    sp[ak.SP_AVOID] = 1.0 if cfg.slave_on else 0.0
    sp[ak.SP_DISTANCE], sp[ak.SP_DELAY], sp[ak.SP_BRAKE] = (sa.distance_m, sa.delay_s,
                                                          sa.brake_accel_m_s2)
    sp[ak.SP_BAND], sp[ak.SP_GO_NO_DATA], sp[ak.SP_TIMEOUT] = (sa.band_m, float(sa.go_no_data),
                                                             sa.data_timeout_s)
    sp[ak.SP_RADIUS], sp[ak.SP_SAFETY] = remote.radius_m, remote.world.safety_distance_m
    sp[ak.SP_CUT] = 1.0 if remote.world.on_collision == "cut" else 0.0
    sp[ak.SP_GROUND], sp[ak.SP_PERIOD] = plant.ground_z_m, 1.0 / spec.rate_hz
    sp[ak.SP_RANGE_MIN], sp[ak.SP_DT_SUB] = spec.range_min_m, plant.integrator_dt_s
    sp[ak.SP_SUB_PER_CTRL], sp[ak.SP_MEMORY] = sub_per_c, sa.memory_s
    sp[ak.SP_BOX_LO_Z], sp[ak.SP_BOX_HI_Z] = plant.guard.lo_m[2], plant.guard.hi_m[2]
    sp[ak.SP_REACTION] = sa.reaction_s
    u = np.ascontiguousarray(ObstacleBins(sa.bins, sa.band_m).u)
    BD = np.full((M, sa.bins), np.nan)
    BT = np.full(M, -math.inf)
    BO = np.zeros((M, 2))
    ST = ak.new_slave_stats(M)
    beams, limits, phases = (np.ascontiguousarray(a) for a in spec.beams())
    n_b = len(beams)
    SS = ak.new_sensor_schedule(M)
    rngs = [np.random.default_rng(sensor_seed_of(seeds[r // D]) + remote.sensor_seed)
            for r in range(M)]

    def draw(r: int) -> tuple[np.ndarray, np.ndarray]:
        """One scan's noise and dropouts, as RangeSensor._draw."""
        g = rngs[r]
        noise = g.normal(0.0, spec.noise_std_m, n_b) if spec.noise_std_m > 0 else np.zeros(n_b)
        lost = (g.random(n_b) < spec.dropout) if spec.dropout > 0 else np.zeros(n_b, np.bool_)
        return noise, lost

    NOISE, LOST = np.zeros((M, n_b)), np.zeros((M, n_b), np.bool_)
    NOISE_NEXT, LOST_NEXT = np.zeros((M, n_b)), np.zeros((M, n_b), np.bool_)
    for r in range(M):
        NOISE[r], LOST[r] = draw(r)
        NOISE_NEXT[r], LOST_NEXT[r] = draw(r)
    SBT, SBO = np.full((M, n_b), np.nan), np.zeros((M, n_b, 3))
    SBD, SBR = np.zeros((M, n_b, 3)), np.full((M, n_b), np.nan)
    OUT = np.full((M, n_b, 3), np.nan)
    # the vertical gaps and their memory: every scan of the last memory_s (a completion
    # may come one tick late, so two slots spare)
    n_mem = math.floor(sa.memory_s * spec.rate_hz + 1e-9) + 2
    VG = np.full((M, 3), math.inf)
    MEMP = np.full((M, n_mem, n_b, 3), np.nan)
    MEMT = np.full((M, n_mem), -math.inf)
    MEMI = np.zeros(M, np.int64)
    REF = np.zeros((M, kern.REF_SIZE))
    HP = np.full((M, ak.NH_MAX, 3), np.nan)
    NHP = np.zeros(M, np.int64)
    scans_taken = np.zeros(M)
    pending: list[tuple[float, np.ndarray, np.ndarray]] = []   # (arrival, rows, points)

    def insert_scans(t_now: float) -> None:
        """The scans that reached the master by ``t_now``, into each row's map."""
        nonlocal MAP, cap
        due = [q for q in pending if q[0] <= t_now + 1e-9]
        if not due:
            return
        pending[:] = [q for q in pending if q[0] > t_now + 1e-9]
        rows = np.concatenate([np.repeat(q[1], n_b) for q in due])
        pts = np.concatenate([q[2].reshape(-1, 3) for q in due])
        ok = np.isfinite(pts[:, 0])
        rows, pts = rows[ok], pts[ok]
        lin, centre, inside = map_voxels(pts, map_lo, res, map_shape)
        rows = rows[inside]
        cv = vector_r_to_v(centre)
        keep = np.all((cv > room_lo_v) & (cv < room_hi_v), axis=1) & ~seen[rows, lin]
        rows, lin, cv = rows[keep], lin[keep], cv[keep]
        key = rows * seen.shape[1] + lin
        _, first = np.unique(key, return_index=True)
        first.sort()
        rows, lin, cv = rows[first], lin[first], cv[first]
        seen[rows, lin] = True
        for r in np.unique(rows):
            new = cv[rows == r]
            n0 = int(N_MAP[r])
            if n0 + len(new) > cap:
                cap = max(2 * cap, int(n0 + len(new)))
                grown = np.zeros((M, cap, 3))
                grown[:, :MAP.shape[1]] = MAP
                MAP = grown
            MAP[r, n0:n0 + len(new)] = new
            N_MAP[r] = n0 + len(new)

    line = DelayLine(delay_steps(delays, dt_link), Xv[:, REFERENCE].copy())
    max_out, err_sq, err_max = np.zeros(M), np.zeros(M), np.zeros(M)
    min_virtual = np.full(M, math.inf)
    t_guard = {"box": np.zeros(M), "ref_speed": np.zeros(M)}
    mapped = np.empty((M, kern.REF_SIZE))
    per_chunk = _whole(1.0, dt_link, "stick chunk / link period")
    pilots = BeginnerBatch.from_seeds(seeds, cfg.duration_s, cfg.style)
    sticks = np.zeros((0, M, 4))
    for k in range(n_link):
        if k % per_chunk == 0:  # the beginners' sticks for the next second, at 1 kHz
            sticks = np.repeat(pilots.values_on_grid(
                k * dt_link + dt_v * np.arange(per_chunk * v_per_link)), D, axis=1)
        base = (k % per_chunk) * v_per_link
        for s in range(v_per_link):
            Uv[:] = sticks[base + s]
            ak.virtual_known_step_batch(Xv, work_v["Z"], work_v["I"], Uv, armed, G, Kv, Pv,
                                        dt_v, 1, work_v["W"], work_v["TAL"], work_v["S"],
                                        work_v["O"], Tv, MAP, N_MAP, N_READ, CLOCK, BQ, NB,
                                        av)
        # the master sends the virtual state; after the delay the slave maps it to R
        # (3.10)-(3.12) and keeps it in its own box
        delayed = line.push(Xv[:, REFERENCE])
        kern.map_virtual_reference_batch(
            np.ascontiguousarray(delayed[:, POS]), np.ascontiguousarray(delayed[:, VEL]),
            np.ascontiguousarray(delayed[:, QUAT]), mapped)
        xi, xi_dot, gflags = guard_reference(plant.guard, mapped[:, POS], mapped[:, VEL])
        REF[:, POS], REF[:, VEL], REF[:, QUAT] = xi, xi_dot, mapped[:, QUAT]
        flying = ST[:, ak.ST_CRASHED] == 0.0
        t_guard["box"] += dt_link * (((gflags & GUARD_BOX) != 0) & flying)
        t_guard["ref_speed"] += dt_link * (((gflags & GUARD_SPEED) != 0) & flying)
        # one link period of the slave: avoidance, control, contacts, sensor (500 Hz)
        ak.slave_ticks_batch(c_per_link, k * c_per_link, dt_c, Xs, Ss, Cs, REF, Ps, on, last,
                             mon, OBS, N_OBS, lo_r, hi_r, sp, u, BD, BT, BO, ST, beams,
                             limits, phases, SS, NOISE, LOST, NOISE_NEXT, LOST_NEXT, SBT, SBO,
                             SBD, SBR, OUT, VG, MEMP, MEMT, MEMI, HP, NHP)
        done_rows = np.flatnonzero(SS[:, ak.SS_COMPLETED] > scans_taken)
        if len(done_rows):  # scans completed: down the link (the same delay), next noise
            scans_taken[done_rows] = SS[done_rows, ak.SS_COMPLETED]
            for d in np.unique(delays[done_rows]):
                sel = done_rows[delays[done_rows] == d]
                pending.append((float(SS[sel[0], ak.SS_T_COMPLETED] + d), sel,
                                OUT[sel].copy()))
            for row in done_rows.tolist():
                NOISE_NEXT[row], LOST_NEXT[row] = draw(row)
        if cfg.master_on:
            insert_scans((k + 1) * dt_link)
        np.maximum(max_out, distance_outside(Xs[:, POS], lo_r, hi_r), out=max_out)
        pv_r = vector_v_to_r(Xv[:, POS])
        e = np.linalg.norm(Xs[:, POS] - pv_r, axis=1)
        err_sq += e * e
        np.maximum(err_max, e, out=err_max)
        ak.obstacle_gaps(np.ascontiguousarray(pv_r), OBS, N_OBS, remote.radius_m, min_virtual)
        if progress is not None and (k + 1) % 50 == 0:
            progress((k + 1) / n_link)
    return _rows(seeds, world_seeds, worlds, cfg, plant, remote, ST, mon, dt_c, max_out,
                 err_sq / n_link, err_max, min_virtual, work_v["TAL"], t_guard,
                 N_MAP - len(box_pts))


def _side(normal: np.ndarray) -> str:
    """From which side the drone touched a surface of outward normal ``normal``."""
    if normal[2] > 0.7:
        return "from above"
    if normal[2] < -0.7:
        return "from below"
    return "from the side"


def _first_collision(st: np.ndarray, world: World) -> dict[str, Any] | None:
    from lab import avoidance_kernels as ak

    if st[ak.ST_COLLISIONS] == 0:
        return None
    what = int(st[ak.ST_HIT_WHAT])
    n = st[ak.ST_HIT_N:ak.ST_HIT_N + 3]
    v = st[ak.ST_HIT_V:ak.ST_HIT_V + 3]
    if what < 0:
        desc = "wall or ceiling"
    else:
        o = world.obstacles[what]
        top = o.center[2] + (o.size[2] if o.kind == "box" else o.height) / 2
        desc = f"obstacle {what + 1} ({o.describe()}, top at {top:.2f} m)"
    return {"t_s": rounded(st[ak.ST_HIT_T], 3),
            "position_r": [rounded(x, 3) for x in st[ak.ST_HIT_P:ak.ST_HIT_P + 3]],
            "velocity_r": [rounded(x, 3) for x in v],
            "speed_m_s": rounded(float(np.linalg.norm(v)), 3),
            "with": desc, "side": _side(n)}


def _rows(seeds: Sequence[int], world_seeds: list[int], worlds: list[World],
          cfg: AvoidanceSweepConfig, plant: Plant, remote: Remote, ST: np.ndarray,
          mon: np.ndarray, dt_c: float, max_out: np.ndarray, err_ms: np.ndarray,
          err_max: np.ndarray, min_virtual: np.ndarray, tal_v: np.ndarray,
          t_guard: dict[str, np.ndarray], map_points: np.ndarray) -> list[dict[str, Any]]:
    from common.sim import kernels as kern
    from lab import avoidance_kernels as ak

    D = len(cfg.delays_s)
    max_tilt = np.degrees(np.arccos(np.clip(mon[:, kern.M_MIN_COS_TILT], -1.0, 1.0)))
    min_alt = mon[:, kern.M_MIN_UP_M] - plant.ground_z_m
    half_safety = 0.5 * remote.world.safety_distance_m
    rows = []
    for i, seed in enumerate(seeds):
        for j, delay in enumerate(cfg.delays_s):
            r = i * D + j
            st = ST[r]
            row: dict[str, Any] = {
                "seed": int(seed), "world_seed": world_seeds[i], "delay_s": float(delay),
                "collisions": int(st[ak.ST_COLLISIONS]),
                "min_obstacle_distance_m": rounded(st[ak.ST_MIN_OBS]),
                "min_wall_distance_m": rounded(st[ak.ST_MIN_WALL]),
                "time_within_safety_s": rounded(st[ak.ST_SAFETY_S], 3),
                "min_virtual_obstacle_distance_m": rounded(min_virtual[r]),
                "max_outside_box_m": rounded(max_out[r]),
                "max_tilt_deg": rounded(max_tilt[r], 3),
                "min_flying_altitude_m": rounded(min_alt[r]),
                "rms_error_m": rounded(math.sqrt(err_ms[r])),
                "max_error_m": rounded(err_max[r]),
                "time_at_limits_s": {
                    "virtual": {n: rounded(tal_v[r, k], 3) for k, n in enumerate(LIMITS)},
                    "slave": {"tilt": rounded(mon[r, kern.M_TILT] * dt_c, 3),
                              "thrust": rounded(mon[r, kern.M_THRUST] * dt_c, 3),
                              "rate": rounded(mon[r, kern.M_RATE] * dt_c, 3),
                              "speed": rounded(mon[r, kern.M_SPEED] * dt_c, 3),
                              **{n: rounded(t[r], 3) for n, t in t_guard.items()},
                              "avoidance": rounded(st[ak.ST_AVOID_S], 3)},
                },
                "map_points": int(map_points[r]),
                "scans": int(st[ak.ST_SCANS]),
                "first_collision": _first_collision(st, worlds[i]),
            }
            v = cfg.bounds.violations(row, plant.envelope)
            if row["collisions"]:
                v.append("collision")
            d = row["min_obstacle_distance_m"]
            if d is None or d < half_safety:
                v.append("too_close")
            row["violations"] = v
            row["collision_free"] = row["collisions"] == 0
            row["inside"] = not v
            rows.append(row)
    return rows


# --------------------------------------------------------------------------------------
# The sweep and its summary
# --------------------------------------------------------------------------------------
def summarise(rows: list[dict[str, Any]], cfg: AvoidanceSweepConfig, plant: Plant,
              remote: Remote, wall_s: float, workers: int = 1) -> dict[str, Any]:
    """Counts, the collision-free fraction, percentiles, the worst flights."""
    def stats(sel: list[dict[str, Any]]) -> dict[str, Any]:
        n_free = sum(r["collision_free"] for r in sel)
        n_in = sum(r["inside"] for r in sel)
        out: dict[str, Any] = {
            "flights": len(sel), "collision_free": n_free,
            "fraction_collision_free": rounded(n_free / len(sel), 6) if sel else None,
            "inside": n_in, "fraction_inside": rounded(n_in / len(sel), 6) if sel else None,
            "collisions": sum(r["collisions"] for r in sel),
            "violations": {v: sum(v in r["violations"] for r in sel) for v in VIOLATIONS},
        }
        for m in METRICS:
            vals = np.array([np.nan if r[m] is None else r[m] for r in sel], float)
            out[m] = _percentiles(vals, low=m in LOW)
        return out

    worst = worst_flights(rows, METRICS, LOW, ("seed", "world_seed", "delay_s"))
    return {
        "pilots": cfg.pilots,
        "seeds": [cfg.seed, cfg.seed + cfg.pilots - 1],
        "delays_s": list(cfg.delays_s),
        "duration_s": cfg.duration_s,
        "settle_s": cfg.settle_s,
        "sticks": list(cfg.style.sticks),
        "avoidance": cfg.sides,
        "world": str(remote.world_path),
        "sensor": remote.sensor.name,
        "on_collision": remote.world.on_collision,
        "bounds": {"max_outside_box_m": cfg.bounds.outside_max_m,
                   "max_tilt_deg": round(cfg.bounds.tilt_max_deg(plant.envelope), 3),
                   "min_flying_altitude_m": "> 0", "collisions": 0,
                   "min_obstacle_distance_m": f">= {0.5 * remote.world.safety_distance_m:g}"},
        "all": stats(rows),
        "by_delay": {f"{d:g}": stats([r for r in rows if r["delay_s"] == d])
                     for d in cfg.delays_s},
        "worst": worst,
        "colliding": [{"seed": r["seed"], "world_seed": r["world_seed"],
                       "delay_s": r["delay_s"], "collisions": r["collisions"],
                       "first_collision": r["first_collision"]}
                      for r in rows if r["collisions"]],
        "outside_bounds": [{"seed": r["seed"], "delay_s": r["delay_s"],
                            "violations": r["violations"]} for r in rows if not r["inside"]],
        "wall_time_s": round(wall_s, 2),
        "flight_seconds_simulated": round(len(rows) * (cfg.duration_s + cfg.settle_s), 1),
        "workers": workers,
        "cpu_count": os.cpu_count(),
    }


def run_sweep(cfg: AvoidanceSweepConfig, plant: Plant, remote: Remote, *,
              show_progress: bool = True, workers: int = 1) -> dict[str, Any]:
    """Every batch of pilots (:func:`lab.batches.fly_batches`); returns
    ``{"flights": [...], "summary": {...}}``."""
    from common.sim import kernels as kern

    if not kern.HAVE_NUMBA:
        raise RuntimeError("the avoidance sweep needs the numba kernels (pip install numba; "
                           "unset QUADTELE_NO_NUMBA)")
    t0 = time.perf_counter()
    workers = max(1, min(int(workers), -(-cfg.pilots // cfg.batch)))
    rows = fly_batches(fly_batch, (plant, remote), cfg, show_progress=show_progress,
                       workers=workers, desc="avoidance sweep", ok_key="collision_free")
    return {"flights": rows, "summary": summarise(rows, cfg, plant, remote,
                                                  time.perf_counter() - t0, workers)}


# --------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------
def plot_histograms(result: dict[str, Any], path: str | Path) -> Path:
    """Histograms of the flight metrics per delay, with the bounds drawn (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, s = result["flights"], result["summary"]
    delays = s["delays_s"]
    half = float(s["bounds"]["min_obstacle_distance_m"].split()[-1])
    panels = [("min_obstacle_distance_m", "min obstacle distance, surface to surface (m)",
               half),
              ("min_virtual_obstacle_distance_m", "virtual drone: min obstacle distance (m)",
               None),
              ("collisions", "collisions", None),
              ("rms_error_m", "RMS error real - virtual (m)", None),
              ("max_tilt_deg", "max tilt (deg)", s["bounds"]["max_tilt_deg"]),
              ("time_within_safety_s", "time within the safety distance (s)", None)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)

    def values(key: str, d: float) -> list[float]:
        return [r[key] for r in rows if r["delay_s"] == d and r[key] is not None]

    histogram_panels(axes.ravel(), panels, values, delays)
    a = s["all"]
    fig.suptitle(f"{s['pilots']} beginner pilots x {len(delays)} delays in random "
                 f"{Path(s['world']).stem} worlds, {s['duration_s']:g} s each, avoidance "
                 f"{s['avoidance']}: {a['collision_free']}/{a['flights']} collision-free")
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m lab.avoidance",
        description="Offline avoidance sweep: seeded beginner pilots, each in a random "
                    "clutter world, through the virtual drone with the master's avoidance, "
                    "the delay line, the slave's box guard and avoidance (its own range "
                    "sensor), the bounded slave law and the emulator's collisions, batched "
                    "on the kernels.")
    add_sweep_arguments(ap, out="build/avoidance.json", duration_s=60.0, batch=25)
    ap.add_argument("--avoidance", choices=SIDES, default="both",
                    help="which side's avoidance flies (default both, as the live system)")
    ap.add_argument("--world", default=None,
                    help=f"world file with a [random] table (default [world] file, else "
                         f"{DEFAULT_WORLD})")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        try:
            delays = tuple(float(x) for x in args.delays.split(",") if x.strip())
        except ValueError:
            raise ValueError(f"--delays must be numbers in s, comma-separated (e.g. 0,0.25), "
                             f"got {args.delays!r}") from None
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        cfg = AvoidanceSweepConfig(pilots=args.pilots, delays_s=delays,
                                   duration_s=args.duration_s, settle_s=args.settle_s,
                                   seed=args.seed, batch=args.batch, sides=args.avoidance,
                                   style=ALL_FOUR if args.sticks == "all" else ROLL_PITCH_ONLY)
        cf = ConfigFile.load(args.config).with_overrides(args.set)
        plant = Plant.from_config(cf)
        remote = Remote.from_config(cf, args.world)
        load_world(remote, plant, world_seed_of(cfg.seed), cfg.start_altitude_m)
    except (ConfigError, ValueError) as exc:
        print(f"avoidance: {exc}", file=sys.stderr)
        return 2
    result = run_sweep(cfg, plant, remote, show_progress=not args.no_progress,
                       workers=args.workers)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
    s = result["summary"]
    a = s["all"]
    print(f"avoidance: {out}: {a['collision_free']}/{a['flights']} flights collision-free, "
          f"{a['inside']}/{a['flights']} inside the bounds, in {s['wall_time_s']:.1f} s")
    for d, st in s["by_delay"].items():
        print(f"  delay {d} s: collision-free {st['collision_free']}/{st['flights']}, "
              f"min obstacle distance {st['min_obstacle_distance_m'].get('min')} m "
              f"(p1 {st['min_obstacle_distance_m'].get('p1')}), max tilt "
              f"{st['max_tilt_deg'].get('max')} deg, RMS p50 {st['rms_error_m'].get('p50')} m")
    for c in s["colliding"][:10]:
        fc = c["first_collision"]
        print(f"  collided: seed {c['seed']} (world {c['world_seed']}) delay {c['delay_s']:g} s: "
              f"{c['collisions']}x, first at {fc['t_s']} s, {fc['speed_m_s']} m/s "
              f"{fc['side']}, {fc['with']}")
    if args.fig:
        print(f"avoidance: figure {plot_histograms(result, args.fig)}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
