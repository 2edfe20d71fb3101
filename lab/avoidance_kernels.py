"""Compiled kernels of the avoidance sweep (lab/avoidance.py): both sides' avoidance, batched.

The live system's avoidance runs one vehicle at a time in Python objects; a sweep of
thousands of minute-long flights needs them on arrays, one compiled loop over the
vehicles. Each kernel here is one of those objects re-stated operation by operation,
calling the project's own compiled pieces wherever they exist, and tests/lab/
test_avoidance_sweep.py checks each against the object it re-states on the same inputs:

* :func:`virtual_known_step_batch` — :meth:`master.virtual_drone.VirtualDrone.step` with
  its :class:`~common.control.obstacle_avoidance.ObstacleAvoidance` (the master side):
  the bins refreshed every ``bins_period_s`` by the compiled
  :func:`~common.control.obstacle_avoidance.nearest_in_bins` over the points read every
  ``points_period_s``, and the compiled :func:`~common.control.envelope_governor.govern`
  (:data:`common.sim.virtual_kernels.govern`) braking for them; the rest of the step
  is :func:`common.sim.virtual_kernels.virtual_step` with those points passed on (it
  passes none);
* :func:`slave_ticks_batch` — the slave's tick for a flying drone
  (:meth:`slave.site.SlaveSite.tick`, from the guarded reference on): the avoidance's
  limit (:func:`slave.avoidance.limit_reference` with
  :meth:`~slave.avoidance.ObstacleBins.distances`), one control period of the emulated
  drone (:func:`common.sim.kernels.emulated_run`, the sweep's own plant), the contacts
  (:meth:`slave.collision.Contacts.after_step`, with the compiled distances of
  :mod:`common.world.geometry`), and the range sensor's beams due
  (:meth:`common.world.sensor.RangeSensor.advance`, casting with the compiled
  :func:`~common.world.geometry.sense_beams`), a completed scan folded into the bins
  (:meth:`~slave.avoidance.ObstacleBins.update`, free space carved along the rays in the
  band) and into the vertical gaps (:meth:`~slave.avoidance.VerticalGaps.update`, the
  last scans' obstacle returns above and below).

``QUADTELE_NO_NUMBA=1`` leaves them plain Python (far too slow for a sweep; the tests
still compare them).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from common.control.obstacle_avoidance import nearest_in_bins
from common.control.workspace import FACES_WALLS
from common.maths.quaternion import Array
from common.sim import virtual_kernels as vk
from common.sim.kernels import HAVE_NUMBA, _jit, emulated_run, rk4_quat_step
from common.sim.numba_cache import drop_stale_cache
from common.world.geometry import nearest_obstacle, nearest_wall, sense_beams
from slave.avoidance import (
    HOLE_POINTS,
    HOLE_RANGE_M,
    ROOM_TOLERANCE_M,
    fold_points,
    fold_scan,
    gather_hole_points,
    vertical_extent,
)

# -- the master's avoidance parameters (AV) -------------------------------------------
AV_ON, AV_BINS_PERIOD, AV_POINTS_PERIOD, AV_BINS, AV_RANGE = range(5)
AV_SIZE = 5

# -- the slave's parameters (SP) -------------------------------------------------------
SP_AVOID, SP_DISTANCE, SP_DELAY, SP_BRAKE, SP_BAND, SP_GO_NO_DATA, SP_TIMEOUT = range(7)
SP_RADIUS, SP_SAFETY, SP_CUT, SP_GROUND, SP_PERIOD, SP_RANGE_MIN, SP_DT_SUB = range(7, 14)
SP_SUB_PER_CTRL, SP_MEMORY, SP_BOX_LO_Z, SP_BOX_HI_Z, SP_REACTION = 14, 15, 16, 17, 18
SP_SIZE = 19

# -- per-vehicle slave statistics (ST) -------------------------------------------------
ST_COLLISIONS, ST_MIN_OBS, ST_MIN_WALL, ST_SAFETY_S, ST_AVOID_S, ST_SCANS = range(6)
ST_TOUCHING, ST_CRASHED, ST_LANDED = range(6, 9)
#: the first collision: time, position (3), velocity (3), normal (3), obstacle (−1 wall)
ST_HIT_T, ST_HIT_P, ST_HIT_V, ST_HIT_N, ST_HIT_WHAT = 9, 10, 13, 16, 19
ST_SIZE = 20

# -- per-vehicle sensor schedule (SS) --------------------------------------------------
SS_T0, SS_DONE, SS_COMPLETED, SS_T_COMPLETED = range(4)
SS_SIZE = 4


def new_slave_stats(n: int) -> Array:
    """Zeroed statistics of ``n`` vehicles (the minimum distances at +inf)."""
    st = np.zeros((n, ST_SIZE))
    st[:, ST_MIN_OBS] = math.inf
    st[:, ST_MIN_WALL] = math.inf
    st[:, ST_HIT_T] = math.nan
    return st


def new_sensor_schedule(n: int) -> Array:
    """Sensor schedules of ``n`` vehicles, none started (the first tick starts them)."""
    ss = np.zeros((n, SS_SIZE))
    ss[:, SS_T0] = math.nan
    return ss


# --------------------------------------------------------------------------------------
# The master side
# --------------------------------------------------------------------------------------
@_jit()
def virtual_known_step(x: Array, z: Array, integ: Array, sticks: Array, armed: bool,
                       G: Array, K: Array, P: Array, dt: float, work: Array, tal: Array,
                       stats: Array, out: Array, Q: Array) -> None:
    """:func:`common.sim.virtual_kernels.virtual_step` with the known obstacles' points
    ``Q`` (m, 3) in V handed to the governor (there: none)."""
    grounded = x[1] <= K[vk.K_FLOOR]
    flags = 0
    tx = ty = tz = 0.0
    if armed:
        phi, theta, wd, T, flags = vk.govern(G, sticks[0], sticks[1], sticks[2], sticks[3],
                                             x, z, dt, Q)
        tx, ty, tz = vk.pid_wrench(phi, theta, wd, x, integ, K, dt, not grounded)
        out[vk.O_PHI], out[vk.O_THETA], out[vk.O_W] = phi, theta, wd
    else:
        T = 0.0
        for i in range(z.shape[0]):
            z[i] = 0.0
    if grounded and T <= K[vk.K_WEIGHT]:
        if armed:
            z[0] = max(z[0], 0.0)
            T = min(T, vk.stick_thrust(sticks[3], x, K))
        y0, y1, y2, y3 = vk.yaw_twist_y(x[6], x[8])
        x[3] = 0.0
        x[4] = 0.0
        x[5] = 0.0
        x[6], x[7], x[8], x[9] = y0, y1, y2, y3
        x[10] = 0.0
        x[11] = 0.0
        x[12] = 0.0
        integ[0] = 0.0
        integ[1] = 0.0
        integ[2] = 0.0
        out[vk.O_T] = T
        out[vk.O_FLAGS] = 0.0
        return
    out[vk.O_T] = T
    out[vk.O_FLAGS] = flags
    if flags != 0:
        for i in range(tal.shape[0]):
            if flags & (1 << i):
                tal[i] += dt
    rk4_quat_step(x, T, tx, ty, tz, dt, P, work, x)
    faces = 0
    for i in range(3):
        faces |= vk.clamp_axis(x, i, K[vk.K_LO + i], K[vk.K_HI + i])
    if faces & FACES_WALLS:
        stats[vk.S_BOX_CLAMPS] += 1.0
    v = math.sqrt(x[3] * x[3] + x[5] * x[5])
    if v > stats[vk.S_MAX_SPEED_XY]:
        stats[vk.S_MAX_SPEED_XY] = v


@_jit()
def refresh_bins(t: float, x: Array, pts: Array, n_map: int, av: Array, clock: Array,
                 n_read: Array, i: int, bins: Array, best_r: Array,
                 best_i: NDArray[np.int64]) -> int:
    """:meth:`ObstacleAvoidance.refresh` of vehicle ``i`` at its time ``t``: the map's
    points (``pts[:n_map]``, append-only) re-read every ``points_period_s`` (the count
    read kept in ``n_read[i]``), re-binned around the position every ``bins_period_s``
    into ``bins`` (the bins' points, in bin order); ``clock[i]`` = (t_points, t_bins).
    Returns the number of bin points (−1: the bins were not refreshed)."""
    force = False
    if t - clock[i, 0] >= av[AV_POINTS_PERIOD] or t < clock[i, 0]:
        n_read[i] = n_map
        clock[i, 0] = t
        force = True
    if force or t - clock[i, 1] >= av[AV_BINS_PERIOD] or t < clock[i, 1]:
        nb = int(av[AV_BINS])
        nearest_in_bins(pts[:n_read[i]], x[0], x[1], x[2], nb, av[AV_RANGE], best_r,
                        best_i)
        m = 0
        for k in range(nb + 2):
            j = best_i[k]
            if j >= 0:
                bins[m, 0], bins[m, 1], bins[m, 2] = pts[j, 0], pts[j, 1], pts[j, 2]
                m += 1
        clock[i, 1] = t
        return m
    return -1


@_jit()
def virtual_known_step_batch(X: Array, Z: Array, I: Array, U: Array, armed: Array,
                             G: Array, K: Array, P: Array, dt: float, n_steps: int,
                             W: Array, TAL: Array, S: Array, O: Array, T: Array,
                             MAP: Array, N_MAP: Array, N_READ: Array, CLOCK: Array,
                             BQ: Array, NB: Array, av: Array) -> None:
    """``n_steps`` of :func:`virtual_known_step` for N vehicles in series, each with its
    master's avoidance (:func:`refresh_bins` before each step, as VirtualDrone.step
    calls ``refresh``): T (N,) their times, MAP (N, cap, 3) the points each master knows
    in V (the first N_MAP[i] valid), N_READ (N,) the count last read, CLOCK (N, 2),
    BQ (N, bins + 2, 3) and NB (N,) the bins' points; ``av`` the :data:`AV_SIZE`
    parameters (``av[AV_ON]`` 0: no avoidance, no points)."""
    nb2 = int(av[AV_BINS]) + 2
    best_r = np.empty(nb2)
    best_i = np.empty(nb2, dtype=np.int64)
    for i in range(X.shape[0]):
        for _ in range(n_steps):
            if av[AV_ON] != 0.0:
                m = refresh_bins(T[i], X[i], MAP[i], N_MAP[i], av, CLOCK, N_READ, i, BQ[i],
                                 best_r, best_i)
                if m >= 0:
                    NB[i] = m
            virtual_known_step(X[i], Z[i], I[i], U[i], armed[i], G, K, P, dt, W[i],
                               TAL[i], S[i], O[i], BQ[i, :NB[i]])
            T[i] += dt


# --------------------------------------------------------------------------------------
# The slave side
# --------------------------------------------------------------------------------------
@_jit()
def fold_vertical(o: Array, d: Array, r: Array, t: float, px: float, py: float, pz: float,
                  lo: Array, hi: Array, reach_m: float, memory_s: float, mem_p: Array,
                  mem_t: Array, slot: int, out: Array) -> None:
    """:meth:`slave.avoidance.VerticalGaps.update`: the scan's obstacle returns (those
    on the room's faces left out, :func:`slave.avoidance.obstacle_returns`) into the
    memory slot ``slot`` of ``mem_p`` (K, beams, 3; NaN: none) at time ``t`` in
    ``mem_t`` (K,), then (d_up, d_down) over the slots of the last ``memory_s`` into
    ``out[0:2]`` (inf: none) and the height pz in ``out[2]``."""
    tol = ROOM_TOLERANCE_M
    mem_t[slot] = t
    for i in range(r.shape[0]):
        ri = r[i]
        ok = math.isfinite(ri)
        for a in range(3):
            c = o[i, a] + d[i, a] * ri if ok else math.nan
            if ok and not (c > lo[a] + tol and c < hi[a] - tol):
                ok = False
            mem_p[slot, i, a] = c
        if not ok:
            mem_p[slot, i, 0] = math.nan
    up, down = math.inf, math.inf
    for s in range(mem_t.shape[0]):
        if t - mem_t[s] <= memory_s:
            up, down = vertical_extent(mem_p[s], px, py, pz, reach_m, up, down)
    out[0], out[1], out[2] = up, down, pz


@_jit()
def fold_remembered(mem_p: Array, mem_t: Array, t: float, memory_s: float, px: float,
                    py: float, pz: float, band_m: float, u: Array, out: Array) -> None:
    """:func:`slave.avoidance.fold_remembered`: the remembered obstacle returns of the
    slots of the last ``memory_s`` (those :func:`fold_vertical` keeps) bound the sectors
    ``out`` (n_bins,) in place, NaN staying NaN (the slave's own compiled loop)."""
    for s in range(mem_t.shape[0]):
        if t - mem_t[s] <= memory_s:
            fold_points(out, mem_p[s], px, py, pz, band_m, u)


#: :data:`slave.avoidance.HOLE_POINTS`, :data:`slave.avoidance.HOLE_RANGE_M`
NH_MAX, HOLE_RANGE_M = HOLE_POINTS, HOLE_RANGE_M


@_jit()
def select_hole_points(mem_p: Array, mem_t: Array, t: float, memory_s: float, px: float,
                       py: float, pz: float, band_m: float, reach_m: float, hp: Array,
                       hd: Array) -> int:
    """:func:`slave.avoidance.hole_points` of the remembered returns of the slots of the
    last ``memory_s`` from (px, py, pz), into ``hp`` (NH_MAX, 3; ``hd`` their distances,
    scratch), in no order (the slave's own loop, slot by slot); their count."""
    n = 0
    for s in range(mem_t.shape[0]):
        if t - mem_t[s] <= memory_s:
            n = gather_hole_points(mem_p[s], px, py, pz, band_m, reach_m, HOLE_RANGE_M,
                                   hp, hd, n)
    return n


@_jit()
def approach_speed(g: float, a_b: float, c: float) -> float:
    """:func:`slave.avoidance.approach_speed` of one gap ``g`` (c = a_b τ)."""
    return math.sqrt(2.0 * a_b * max(g, 0.0) + c * c) - c


@_jit()
def cut_toward(w: Array, u: Array, allowed: Array, passes: int) -> bool:
    """:func:`slave.avoidance.cut_toward` on the 2-vector ``w`` in place."""
    cut = False
    for _ in range(passes):
        kmax, omax = 0, -math.inf
        for k in range(u.shape[0]):
            over = u[k, 0] * w[0] + u[k, 1] * w[1] - allowed[k]
            if over > omax:
                kmax, omax = k, over
        if omax <= 1e-12:
            return cut
        w[0] -= omax * u[kmax, 0]
        w[1] -= omax * u[kmax, 1]
        cut = True
    t = 1.0
    for k in range(u.shape[0]):
        into = u[k, 0] * w[0] + u[k, 1] * w[1]
        if into - allowed[k] > 1e-12:
            t = min(t, allowed[k] / into)
    if t < 1.0:
        t = max(t, 0.0)
        w[0] *= t
        w[1] *= t
    return cut


@_jit()
def vertical_cut(sign: float, d_z: float, edge: float, z: float, lead_z: float,
                 vel_z: float, vz: float, sp: Array) -> tuple[float, float, bool]:
    """The vertical of :func:`slave.avoidance.limit_reference` toward ``sign`` (+1 up,
    −1 down), the obstacle ``d_z`` away (inf: none), the box's height ``edge`` winning,
    from the drone's height ``z``: (lead, speed, cut)."""
    if d_z == math.inf:
        return lead_z, vel_z, False
    g = d_z - sp[SP_RADIUS] - sp[SP_DISTANCE]
    lead_ok = max(g - max(sign * vz, 0.0) * sp[SP_DELAY], 0.0)
    lead_ok = max(lead_ok, sign * (edge - z))
    speed_ok = math.sqrt(2.0 * sp[SP_BRAKE] * max(g, 0.0))
    cut = False
    if sign * lead_z > lead_ok:
        lead_z, cut = sign * lead_ok, True
        if sign * vel_z < 0.0:
            vel_z = 0.0
    if sign * vel_z > speed_ok:
        vel_z, cut = sign * speed_ok, True
    return lead_z, vel_z, cut


@_jit()
def limit_reference(ref: Array, x: Array, d: Array, u: Array, sp: Array, work: Array,
                    d_up: float = math.inf, d_down: float = math.inf,
                    hp: Array = np.zeros((0, 3)), nh: int = 0,  # noqa: B008 (numba:
                    hwork: Array = np.zeros((0, 4))  # noqa: B008  no None arrays)
                    ) -> bool:
    """:func:`slave.avoidance.limit_reference` on the reference row ``ref`` (ξ, ξ̇, q_ψ;
    REF_SIZE) in place, with the sector distances ``d`` and the vertical ones ``d_up``,
    ``d_down`` from the drone at ``x`` (the box's heights ``sp[SP_BOX_LO_Z]``,
    ``sp[SP_BOX_HI_Z]`` winning) and the first ``nh`` hole points ``hp``
    (:func:`slave.avoidance.hole_bounds`); True if it was cut. ``work`` (4, n_bins ≥ 4)
    and ``hwork`` (n_bins + NH_MAX, 4) scratch."""
    n = u.shape[0]
    c = sp[SP_BRAKE] * sp[SP_REACTION]
    lead_z, vel_z = ref[2] - x[2], ref[5]
    lead_z, vel_z, cut_up = vertical_cut(1.0, d_up, sp[SP_BOX_LO_Z], x[2], lead_z, vel_z,
                                         x[5], sp)
    lead_z, vel_z, cut_down = vertical_cut(-1.0, d_down, sp[SP_BOX_HI_Z], x[2], lead_z,
                                           vel_z, x[5], sp)
    cut_z = cut_up or cut_down
    al, asp = work[0], work[1]
    for k in range(n):
        g = d[k] - sp[SP_RADIUS] - sp[SP_DISTANCE]
        if math.isnan(g):
            g = math.inf if sp[SP_GO_NO_DATA] != 0.0 else 0.0
        vi = u[k, 0] * x[3] + u[k, 1] * x[4]
        al[k] = max(g - max(vi, 0.0) * sp[SP_DELAY], 0.0)
        asp[k] = approach_speed(g, sp[SP_BRAKE], c)
    lead, vel = work[2], work[3]
    lead[0], lead[1] = ref[0] - x[0], ref[1] - x[1]
    vel[0], vel[1] = ref[3], ref[4]
    if nh > 0:
        for k in range(n):
            hwork[k, 0], hwork[k, 1], hwork[k, 2], hwork[k, 3] = u[k, 0], u[k, 1], al[k], asp[k]
        for j in range(nh):
            dx, dy, dz = hp[j, 0] - x[0], hp[j, 1] - x[1], hp[j, 2] - x[2]
            rho = math.hypot(dx, dy)
            dd = math.hypot(rho, dz)
            m_h, m_z = rho / dd, dz / dd
            g = dd - sp[SP_RADIUS] - sp[SP_DISTANCE]
            vm = (dx * x[3] + dy * x[4] + dz * x[5]) / dd
            lead_3d = max(g - max(vm, 0.0) * sp[SP_DELAY], 0.0)
            speed_3d = approach_speed(g, sp[SP_BRAKE], c)
            k = n + j
            hwork[k, 0], hwork[k, 1] = dx / rho, dy / rho
            hwork[k, 2] = max(lead_3d - m_z * lead_z, 0.0) / m_h
            hwork[k, 3] = max(speed_3d - m_z * vel_z, 0.0) / m_h
        uu = hwork[:n + nh, 0:2]
        cut_lead = cut_toward(lead, uu, hwork[:n + nh, 2], 3)
        cut_vel = cut_toward(vel, uu, hwork[:n + nh, 3], 3)
    else:
        cut_lead = cut_toward(lead, u, al, 3)
        cut_vel = cut_toward(vel, u, asp, 3)
    if not (cut_lead or cut_vel or cut_z):
        return False
    ref[0], ref[1] = x[0] + lead[0], x[1] + lead[1]
    ref[3], ref[4] = vel[0], vel[1]
    if cut_z:
        ref[2] = x[2] + lead_z
        ref[5] = vel_z
    return True


@_jit()
def resolve(x: Array, n0: float, n1: float, n2: float, depth: float) -> None:
    """:func:`slave.collision.resolve_contact` in place."""
    x[0] += depth * n0
    x[1] += depth * n1
    x[2] += depth * n2
    vn = x[3] * n0 + x[4] * n1 + x[5] * n2
    if vn < 0.0:
        x[3] -= vn * n0
        x[4] -= vn * n1
        x[5] -= vn * n2


@_jit()
def after_step(x: Array, obs: Array, lo: Array, hi: Array, sp: Array, step_s: float,
               t: float, st: Array, nrm: Array) -> bool:
    """:meth:`slave.collision.Contacts.after_step` for the state ``x`` (in place) and
    the statistics row ``st`` (layout ``ST_*``); True when a collision began (the
    first one's time, position, velocity, normal and obstacle kept)."""
    r = sp[SP_RADIUS]
    d_obs, k = nearest_obstacle(obs, x[0], x[1], x[2], nrm)
    n0, n1, n2 = nrm[0], nrm[1], nrm[2]
    d_wall = nearest_wall(lo, hi, x[0], x[1], x[2], nrm)
    gap_obs, gap_wall = d_obs - r, d_wall - r
    st[ST_MIN_OBS] = min(st[ST_MIN_OBS], gap_obs)
    st[ST_MIN_WALL] = min(st[ST_MIN_WALL], gap_wall)
    if gap_obs < sp[SP_SAFETY]:
        st[ST_SAFETY_S] += step_s
    touching = gap_obs < 0.0 or gap_wall < 0.0
    began = touching and st[ST_TOUCHING] == 0.0
    if touching:
        if began and st[ST_COLLISIONS] == 0.0:  # the first: where, how fast, what
            st[ST_HIT_T] = t
            for j in range(3):
                st[ST_HIT_P + j] = x[j]
                st[ST_HIT_V + j] = x[3 + j]
            wall = gap_wall < gap_obs
            st[ST_HIT_N], st[ST_HIT_N + 1], st[ST_HIT_N + 2] = (
                (nrm[0], nrm[1], nrm[2]) if wall else (n0, n1, n2))
            st[ST_HIT_WHAT] = -1.0 if wall else float(k)
        if gap_obs < 0.0:
            resolve(x, n0, n1, n2, -gap_obs)
        if gap_wall < 0.0:
            resolve(x, nrm[0], nrm[1], nrm[2], -gap_wall)
        if began:
            st[ST_COLLISIONS] += 1.0
            if sp[SP_CUT] != 0.0:
                st[ST_CRASHED] = 1.0
    st[ST_TOUCHING] = 1.0 if touching else 0.0
    return began


@_jit()
def advance_sensor(t: float, x: Array, obs: Array, lo: Array, hi: Array, beams: Array,
                   limits: Array, phases: Array, sp: Array, ss: Array, noise: Array,
                   lost: Array, bt: Array, bo: Array, bd: Array, br: Array) -> bool:
    """:meth:`common.world.sensor.RangeSensor.advance` of one vehicle at its state ``x``
    (after the tick's step): the beams due by ``t`` cast into the scan buffers (bt, bo,
    bd, br); True when that completes the scan (the caller folds it and draws the next
    scan's noise); ``ss`` the schedule (layout ``SS_*``)."""
    if math.isnan(ss[SS_T0]):
        ss[SS_T0] = t
    phase = (t - ss[SS_T0]) / sp[SP_PERIOD]
    n = beams.shape[0]
    upto = n if phase >= 1.0 else int(np.searchsorted(phases, phase, side="right"))
    done = int(ss[SS_DONE])
    if upto > done:
        sense_beams(obs, lo, hi, beams, limits, done, upto, x[6:10], x[0:3], t, noise, lost,
                    sp[SP_RANGE_MIN], bt, bo, bd, br)
        done = upto
    ss[SS_DONE] = done
    if done < n:
        return False
    ss[SS_T0] += sp[SP_PERIOD] * max(1.0, math.floor(phase))
    ss[SS_DONE] = 0.0
    return True


@_jit()
def slave_ticks_batch(n_ticks: int, tick0: int, dt: float, X: Array, S: Array, C: Array,
                      REF: Array, P: Array, on: Array, last: Array, mon: Array,
                      OBS: Array, N_OBS: Array, lo: Array, hi: Array, sp: Array,
                      u: Array, BD: Array, BT: Array, BO: Array, ST: Array,
                      beams: Array, limits: Array, phases: Array, SS: Array,
                      NOISE: Array, LOST: Array, NOISE_NEXT: Array, LOST_NEXT: Array,
                      SBT: Array, SBO: Array, SBD: Array, SBR: Array, OUT: Array,
                      VG: Array, MEMP: Array, MEMT: Array, MEMI: NDArray[np.int64],
                      HP: Array, NHP: NDArray[np.int64]) -> None:
    """``n_ticks`` slave ticks (each ``dt``, at times (tick0 + j)·dt) of N flying
    drones in series, from the guarded reference REF (N, REF_SIZE) held: the avoidance's
    limit on it (when ``sp[SP_AVOID]``; the bins BD (N, n_bins) measured at BT (N,)
    from BO (N, 2)), one control period (:func:`~common.sim.kernels.emulated_run`, motors
    ``on``), the contacts (OBS (N, n, O_SIZE) the obstacles, the first N_OBS[i];
    statistics ST (N, ST_SIZE)), and the sensor's beams (buffers SBT, SBO, SBD, SBR per
    vehicle; NOISE/LOST the current scan's draws, *_NEXT the next one's, copied in at a
    completion; a completed scan's returns as points in R in OUT (N, beams, 3), NaN
    where none). The vertical gaps (:class:`slave.avoidance.VerticalGaps`): VG (N, 3)
    (d_up, d_down, the height they were measured at, at BT), from the memory MEMP (N, K,
    beams, 3) of the last scans' obstacle returns at times MEMT (N, K), MEMI (N,) the
    next slot. A collision with ``sp[SP_CUT]`` stops the motors; a crashed drone that
    reaches the floor rests there (landed: no more ticks)."""
    n_sub = int(sp[SP_SUB_PER_CTRL])
    dt_sub = sp[SP_DT_SUB]
    work = np.empty((5, 13))
    lim_work = np.empty((4, u.shape[0]))
    fold_work = np.empty((2, u.shape[0]))
    hwork = np.zeros((u.shape[0] + NH_MAX, 4))
    hd = np.empty(HP.shape[1])
    dist = np.empty(u.shape[0])
    ref = np.empty(REF.shape[1])
    nrm = np.empty(3)
    for i in range(X.shape[0]):
        st = ST[i]
        obs = OBS[i, :N_OBS[i]]
        x = X[i]
        for j in range(n_ticks):
            if st[ST_LANDED] != 0.0:
                break
            t = (tick0 + j) * dt
            for m in range(ref.shape[0]):
                ref[m] = REF[i, m]
            if sp[SP_AVOID] != 0.0 and st[ST_CRASHED] == 0.0:
                d = BD[i]
                d_up, d_down, nh = math.inf, math.inf, 0
                if t - BT[i] > sp[SP_TIMEOUT]:  # stale: no data, no bound up or down
                    for k in range(d.shape[0]):
                        dist[k] = math.nan
                else:
                    sx, sy = x[0] - BO[i, 0], x[1] - BO[i, 1]
                    for k in range(d.shape[0]):
                        dist[k] = d[k] - (u[k, 0] * sx + u[k, 1] * sy)
                    rise = x[2] - VG[i, 2]
                    d_up, d_down = VG[i, 0] - rise, VG[i, 1] + rise
                    nh = int(NHP[i])
                if limit_reference(ref, x, dist, u, sp, lim_work, d_up, d_down, HP[i], nh,
                                   hwork):
                    st[ST_AVOID_S] += dt
            if st[ST_CRASHED] != 0.0:
                on[i] = False
            emulated_run(x, S[i], C[i], ref, P, dt_sub, n_sub, n_sub, 0, on[i], last[i],
                         work, mon[i])
            after_step(x, obs, lo, hi, sp, dt, t, st, nrm)
            if st[ST_CRASHED] != 0.0 and x[2] <= sp[SP_GROUND]:
                x[2] = sp[SP_GROUND]                      # the fall ends on the floor
                for m in range(3, 6):
                    x[m] = 0.0
                for m in range(10, 13):
                    x[m] = 0.0
                st[ST_LANDED] = 1.0
            if advance_sensor(t, x, obs, lo, hi, beams, limits, phases, sp, SS[i],
                              NOISE[i], LOST[i], SBT[i], SBO[i], SBD[i], SBR[i]):
                fold_scan(SBO[i], SBD[i], SBR[i], limits, x[0], x[1], x[2], u.shape[0],
                          sp[SP_BAND], u, BD[i], sp[SP_GO_NO_DATA] != 0.0, fold_work,
                          lo[2] + ROOM_TOLERANCE_M, hi[2] - ROOM_TOLERANCE_M)
                fold_vertical(SBO[i], SBD[i], SBR[i], t, x[0], x[1], x[2], lo, hi,
                              sp[SP_RADIUS] + sp[SP_DISTANCE], sp[SP_MEMORY], MEMP[i],
                              MEMT[i], MEMI[i], VG[i])
                fold_remembered(MEMP[i], MEMT[i], t, sp[SP_MEMORY], x[0], x[1], x[2],
                                sp[SP_BAND], u, BD[i])
                NHP[i] = select_hole_points(MEMP[i], MEMT[i], t, sp[SP_MEMORY], x[0], x[1],
                                            x[2], sp[SP_BAND], sp[SP_RADIUS] + sp[SP_DISTANCE],
                                            HP[i], hd)
                MEMI[i] = (MEMI[i] + 1) % MEMT.shape[1]
                BT[i] = t
                BO[i, 0], BO[i, 1] = x[0], x[1]
                st[ST_SCANS] += 1.0
                SS[i, SS_COMPLETED] += 1.0
                SS[i, SS_T_COMPLETED] = t
                for m in range(SBR.shape[1]):
                    rm = SBR[i, m]
                    for a in range(3):
                        OUT[i, m, a] = (SBO[i, m, a] + rm * SBD[i, m, a] if math.isfinite(rm)
                                        else math.nan)
                for m in range(NOISE.shape[1]):
                    NOISE[i, m] = NOISE_NEXT[i, m]
                    LOST[i, m] = LOST_NEXT[i, m]


@_jit()
def obstacle_gaps(P: Array, OBS: Array, N_OBS: Array, radius_m: float, out: Array) -> None:
    """The gap between a sphere of ``radius_m`` at each point of P (N, 3) (R) and the
    nearest obstacle of its world (OBS (N, n, O_SIZE), the first N_OBS[i]), kept as the
    running minimum in ``out`` (N,): where the virtual drone flew, against the truth."""
    nrm = np.empty(3)
    for i in range(P.shape[0]):
        d, _ = nearest_obstacle(OBS[i, :N_OBS[i]], P[i, 0], P[i, 1], P[i, 2], nrm)
        if d - radius_m < out[i]:
            out[i] = d - radius_m


def _drop_stale_cache() -> None:
    """Numba keys a function's on-disk cache on its own file only: the kernels here
    inline the governor, the virtual and emulated drones' kernels, the geometry and the
    bins, so an edit there would leave a stale compiled sweep. A stamp of those sources
    next to the cache drops this module's cached kernels when they change
    (:mod:`common.sim.numba_cache`, as for common/sim/virtual_kernels.py)."""
    import slave.avoidance
    from common.control import envelope_governor, obstacle_avoidance, workspace
    from common.sim import kernels
    from common.world import geometry

    drop_stale_cache(virtual_known_step, "avoidance_kernels",
                     (envelope_governor, obstacle_avoidance, workspace, kernels, vk, geometry,
                      slave.avoidance))


if HAVE_NUMBA:
    _drop_stale_cache()
