"""Offline flight-envelope sweep: N seeded beginners through the whole chain (design §8).

``python -m lab.envelope --pilots 1000 --out build/envelope.json`` flies every
beginner pilot of :mod:`common.sim.beginner` (seeds ``seed … seed+N−1``) through the
same chain as the live system, batched on the compiled kernels, once per link delay::

    beginner sticks ──► virtual drone (1 kHz, envelope governor, box braking)
        ──► reference ξ_v, ξ̇_v, q_v sampled at the link rate (100 Hz, as the master sends)
        ──► delay line (0 and 250 ms by default)
        ──► V→R mapping q_r←v (3.10)–(3.12) ──► the slave's box guard
        ──► bounded slave law + mixer + motors + quaternion model
            (500 Hz control, 1 ms RK4: :func:`common.sim.kernels.emulated_run_batch_parallel`)

Both drones start hovering at ``start_altitude_m`` (1 m) in the middle of the box,
armed; the pilot flies for ``duration_s``, then lets go of the sticks for ``settle_s``
while the (delayed) real drone catches up. The virtual drone does not depend on the
delay, so it is flown once per pilot and its references feed every delay.

Per flight (one row per pilot per delay, in ``flights``):

* ``max_outside_box_m`` — largest Euclidean distance of the real drone from the
  ``[workspace]`` box (mapped to R), sampled at every control period (500 Hz);
* ``max_tilt_deg`` — largest angle between the body up axis and z_r (500 Hz);
* ``min_flying_altitude_m`` — lowest z_r above the ``[slave] ground_z_m`` floor while
  flying (the whole flight: it starts and stays airborne). The sweep has no ground
  contact model: a flight that reaches the floor shows here as a value ≤ 0;
* ``rms_error_m``, ``max_error_m`` — ‖ξ_r − q_r←v ξ_v q_r←v*‖ of the real and the
  virtual drone *at the same instant* (100 Hz), as the master's error statistics;
* ``time_at_limits_s`` — seconds spent at each limit: ``virtual`` (the governor of the
  virtual drone, per :class:`~common.sim.virtual_batch.VirtualDroneBatch`) and
  ``slave`` (the bounded law's ``tilt``, ``thrust``, ``rate``, ``speed`` bits at every
  control period, the box guard's ``box`` and ``ref_speed`` at every reference);
* ``inside`` — the flight is within the bounds of :class:`Bounds`.

``summary`` holds the counts, the fraction of flights inside the bounds (overall and per
delay), percentiles of every metric per delay, the worst flights (seed and delay) and
the wall time. ``--fig`` draws the histograms (matplotlib, Agg).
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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from common.config import ConfigError, ConfigFile
from common.config.paths import DEFAULT_CONFIG
from common.control.box_guard import (
    GUARD_BOX,
    GUARD_SPEED,
    BoxGuard,
    box_v_to_r,
    distance_outside,
    guard_reference,
)
from common.control.envelope import Envelope
from common.control.envelope_governor import GovernorConfig
from common.control.quaternion_feedback import QuaternionGains
from common.control.virtual_pid import VirtualPIDGains
from common.control.workspace import Workspace
from common.maths.delay_line import DelayLine, delay_steps
from common.maths.frames import vector_v_to_r
from common.maths.quaternion import Array
from common.models.params import QuadParams
from common.models.state import POS, QUAT, REFERENCE, VEL
from common.rounding import rounded
from common.sim.beginner import ALL_FOUR, ROLL_PITCH_ONLY, BeginnerBatch, BeginnerStyle
from lab.batches import fly_batches

log = logging.getLogger(__name__)


#: The metrics of a flight row, in the order of the table.
METRICS = ("max_outside_box_m", "max_tilt_deg", "min_flying_altitude_m", "rms_error_m",
           "max_error_m")


# --------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------
def tilt_deg(q: ArrayLike) -> Array:
    """Angle (deg) between the body up axis and z_r for attitudes q (..., 4) in R:
    cos θ = 1 − 2(q1² + q2²), the (3, 3) entry of R(q) (2.46)."""
    q = np.asarray(q, float)
    n2 = np.sum(q * q, axis=-1)
    c = 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2) / n2
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def workspace_box_r(ws: Workspace) -> tuple[Array, Array]:
    """The ``[workspace]`` box (3.9), given in V, as (lo_r, hi_r) in R."""
    return box_v_to_r(ws.lo, ws.hi)


@dataclass(frozen=True)
class Bounds:
    """What *inside the envelope* means for one flight (design §8).

    The real drone never more than ``outside_max_m`` outside the workspace box, its tilt
    never above the envelope's tilt limit + ``tilt_margin_deg``, and its altitude while
    flying always above the floor (it never touches it).
    """

    outside_max_m: float = 0.1
    tilt_margin_deg: float = 10.0

    def tilt_max_deg(self, envelope: Envelope) -> float:
        return math.degrees(envelope.tilt_max_rad) + self.tilt_margin_deg

    def violations(self, row: dict[str, Any], envelope: Envelope) -> list[str]:
        """The bounds a flight row breaks: 'outside_box', 'tilt', 'floor' (a metric that
        is None, i.e. not finite — a diverged simulation — breaks its bound)."""
        def ok(v: float | None, test: Callable[[float], bool]) -> bool:
            return v is not None and test(v)

        out = []
        if not ok(row["max_outside_box_m"], lambda v: v <= self.outside_max_m):
            out.append("outside_box")
        if not ok(row["max_tilt_deg"], lambda v: v <= self.tilt_max_deg(envelope)):
            out.append("tilt")
        if not ok(row["min_flying_altitude_m"], lambda v: v > 0.0):
            out.append("floor")
        return out


@dataclass(frozen=True)
class SweepConfig:
    """One sweep: which pilots, delays, durations and rates."""

    pilots: int = 1000
    delays_s: tuple[float, ...] = (0.0, 0.25)
    duration_s: float = 40.0
    settle_s: float = 3.0
    seed: int = 0
    batch: int = 125
    style: BeginnerStyle = ALL_FOUR
    start_altitude_m: float = 1.0
    link_rate_hz: float = 100.0
    bounds: Bounds = field(default_factory=Bounds)

    def __post_init__(self) -> None:
        """Refuse a sweep that cannot be flown, naming the command-line flag."""
        if self.pilots < 1 or self.batch < 1:
            raise ValueError(f"--pilots and --batch must be >= 1, got {self.pilots}, "
                             f"{self.batch}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed}")
        if not self.delays_s or any(not math.isfinite(d) or d < 0 for d in self.delays_s):
            raise ValueError(f"--delays must be finite and >= 0 s, got {self.delays_s}")
        if len(set(self.delays_s)) != len(self.delays_s):
            raise ValueError(f"--delays must not repeat a delay, got {self.delays_s}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"--duration-s must be > 0, got {self.duration_s}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ValueError(f"--settle-s must be >= 0, got {self.settle_s}")

    @property
    def seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.pilots))


@dataclass(frozen=True)
class Plant:
    """Everything read from the config file that the chain needs."""

    params: QuadParams
    slave_gains: QuaternionGains
    pid_gains: VirtualPIDGains
    envelope: Envelope
    governor: GovernorConfig
    workspace: Workspace
    guard: BoxGuard
    virtual_dt_s: float
    control_rate_hz: float
    integrator_dt_s: float
    ground_z_m: float

    @classmethod
    def from_config(cls, cf: ConfigFile) -> Plant:
        p = QuadParams.from_section(cf.section("vehicle"))
        env_sec = cf.section("envelope", required=False)
        env = Envelope.from_section(p, env_sec)
        ws = Workspace.from_section(cf.section("workspace"))
        sl = cf.section("slave", required=False)
        ground = sl.float("ground_z_m", 0.0)
        return cls(
            params=p,
            slave_gains=QuaternionGains.from_section(cf.section("controller.slave")),
            pid_gains=VirtualPIDGains.from_section(cf.section("virtual", required=False)),
            envelope=env,
            governor=GovernorConfig.from_section(env_sec),
            workspace=ws,
            guard=BoxGuard.from_workspace(ws.lo, ws.hi, env, ground_z_m=ground),
            virtual_dt_s=1.0 / cf.section("virtual", required=False).float(
                "sim_rate_hz", 1000.0, gt=0),
            control_rate_hz=sl.float("rate_hz", 500.0, gt=0),
            integrator_dt_s=sl.float("integrator_dt_s", 1e-3, gt=0),
            ground_z_m=ground,
        )


def _whole(a: float, b: float, what: str) -> int:
    n = round(a / b)
    if n < 1 or abs(n * b - a) > 1e-9 * max(1.0, a):
        raise ValueError(f"{what}: {a:g} s is not a whole number of {b:g} s")
    return int(n)


# --------------------------------------------------------------------------------------
# One batch of pilots
# --------------------------------------------------------------------------------------
GUARD_LIMITS = (("box", GUARD_BOX), ("ref_speed", GUARD_SPEED))


def fly_batch(plant: Plant, cfg: SweepConfig, seeds: Sequence[int],
              progress: Callable[[float], None] | None = None) -> list[dict[str, Any]]:
    """Fly the pilots ``seeds`` at every delay of ``cfg``; one row per (pilot, delay).

    ``progress(fraction)`` is called with the share of this batch's flight time done.
    """
    from common.sim import kernels as kern
    from common.sim.batch import BatchSimulator
    from common.sim.virtual_batch import VirtualDroneBatch

    B, D = len(seeds), len(cfg.delays_s)
    M = B * D                                     # rows: pilot-major, row = i·D + j
    dt_v = plant.virtual_dt_s
    dt_link = 1.0 / cfg.link_rate_hz
    v_per_link = _whole(dt_link, dt_v, "link period / virtual step")
    n_link = _whole(cfg.duration_s + cfg.settle_s, dt_link, "flight time / link period")

    pilots = BeginnerBatch.from_seeds(seeds, cfg.duration_s, cfg.style)
    vb = VirtualDroneBatch(plant.params, plant.pid_gains, plant.envelope, plant.workspace, B,
                           governor_config=plant.governor, parallel=False)
    start_v = 0.5 * (plant.workspace.lo + plant.workspace.hi)
    start_v[1] = plant.workspace.lo[1] + cfg.start_altitude_m
    vb.reset(np.broadcast_to(start_v, (B, 3)), 0.0)
    armed = np.ones(B, dtype=bool)

    # the real drones: hovering at the mapped start, rotors at hover, bounded law
    x0 = np.zeros((M, 13))
    x0[:, POS] = vector_v_to_r(start_v)
    x0[:, 6] = 1.0
    slave = BatchSimulator(plant.params, plant.slave_gains, x0, dt_s=plant.integrator_dt_s,
                           control_rate_hz=plant.control_rate_hz, backend="numba",
                           parallel=False, envelope=plant.envelope)
    n_sub = _whole(dt_link, plant.integrator_dt_s, "link period / RK4 substep")

    def reference_v(state: Array) -> Array:
        """ξ_v, ξ̇_v, q_v of the virtual drones (B, 10), one per delay row (M, 10)."""
        return np.repeat(state[:, REFERENCE], D, axis=0)

    line = DelayLine(np.tile(delay_steps(np.asarray(cfg.delays_s), dt_link), B),
                     reference_v(vb.state))
    lo_r, hi_r = workspace_box_r(plant.workspace)
    max_out = np.zeros(M)
    err_sq = np.zeros(M)
    err_max = np.zeros(M)
    t_guard = {k: np.zeros(M) for k, _ in GUARD_LIMITS}
    mapped = np.empty((M, kern.REF_SIZE))
    per_chunk = _whole(1.0, dt_link, "stick chunk / link period")
    sticks = np.zeros((0, B, 4))
    for k in range(n_link):
        if k % per_chunk == 0:  # the beginners' sticks for the next second, at 1 kHz
            sticks = pilots.values_on_grid(k * dt_link + dt_v * np.arange(per_chunk
                                                                          * v_per_link))
        base = (k % per_chunk) * v_per_link
        for s in range(v_per_link):
            vb.step(sticks[base + s], armed, dt_v)
        # the master sends the virtual state; it reaches the slave after the delay,
        # which maps it to R (3.10)-(3.12) and keeps it in its own box
        delayed = line.push(reference_v(vb.state))
        kern.map_virtual_reference_batch(
            np.ascontiguousarray(delayed[:, POS]), np.ascontiguousarray(delayed[:, VEL]),
            np.ascontiguousarray(delayed[:, QUAT]), mapped)
        xi, xi_dot, gflags = guard_reference(plant.guard, mapped[:, POS], mapped[:, VEL])
        slave.set_reference_r(xi, xi_dot, mapped[:, QUAT])
        for name, bit in GUARD_LIMITS:
            t_guard[name] += dt_link * ((gflags & bit) != 0)
        # one link period of the slave: 500 Hz control, 1 ms RK4 (tilt and height
        # extremes at every substep in the monitor)
        slave.step(n_sub)
        X = slave.X
        np.maximum(max_out, distance_outside(X[:, POS], lo_r, hi_r), out=max_out)
        # real vs virtual at the same instant (the end of this link period)
        e = np.linalg.norm(X[:, POS] - vector_v_to_r(reference_v(vb.state)[:, POS]), axis=1)
        err_sq += e * e
        np.maximum(err_max, e, out=err_max)
        if progress is not None and (k + 1) % 50 == 0:
            progress((k + 1) / n_link)
    mon = slave.monitor
    tc = slave.control_period_s
    t_slave = {"tilt": mon[:, kern.M_TILT] * tc, "thrust": mon[:, kern.M_THRUST] * tc,
               "rate": mon[:, kern.M_RATE] * tc, "speed": mon[:, kern.M_SPEED] * tc}
    max_tilt = np.degrees(np.arccos(np.clip(mon[:, kern.M_MIN_COS_TILT], -1.0, 1.0)))
    min_alt = mon[:, kern.M_MIN_UP_M] - plant.ground_z_m
    v_times = {n: np.array(t) for n, t in vb.time_at_limits_s.items()}
    rows = []
    for i, seed in enumerate(seeds):
        for j, delay in enumerate(cfg.delays_s):
            r = i * D + j
            row: dict[str, Any] = {
                "seed": int(seed),
                "delay_s": float(delay),
                "max_outside_box_m": rounded(max_out[r]),
                "max_tilt_deg": rounded(max_tilt[r], 3),
                "min_flying_altitude_m": rounded(min_alt[r]),
                "rms_error_m": rounded(math.sqrt(err_sq[r] / n_link)),
                "max_error_m": rounded(err_max[r]),
                "time_at_limits_s": {
                    "virtual": {n: rounded(v[i], 3) for n, v in v_times.items()},
                    "slave": {**{n: rounded(t[r], 3) for n, t in t_slave.items()},
                              **{n: rounded(t_guard[n][r], 3) for n, _ in GUARD_LIMITS}},
                },
            }
            row["violations"] = cfg.bounds.violations(row, plant.envelope)
            row["inside"] = not row["violations"]
            rows.append(row)
    return rows


# --------------------------------------------------------------------------------------
# The sweep and its summary
# --------------------------------------------------------------------------------------
def _percentiles(v: Array, low: bool = False) -> dict[str, float | None]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {}
    if low:  # a minimum metric: the low tail matters
        return {"min": rounded(v.min()), "p1": rounded(np.percentile(v, 1)),
                "p10": rounded(np.percentile(v, 10)), "p50": rounded(np.percentile(v, 50)),
                "max": rounded(v.max())}
    return {"p50": rounded(np.percentile(v, 50)), "p90": rounded(np.percentile(v, 90)),
            "p99": rounded(np.percentile(v, 99)), "max": rounded(v.max()),
            "mean": rounded(v.mean())}


def worst_flights(rows: list[dict[str, Any]], metrics: Sequence[str], low: set[str] |
                  frozenset[str], keys: Sequence[str] = ("seed", "delay_s")
                  ) -> dict[str, Any]:
    """Per metric the flight with its worst value (the least for those in ``low``, else
    the largest; a None, not finite, is passed over): its ``keys`` and the value."""
    worst: dict[str, Any] = {}
    for m in metrics:
        is_low = m in low

        def key(r: dict[str, Any], m: str = m, is_low: bool = is_low) -> float:
            return r[m] if r[m] is not None else (math.inf if is_low else -math.inf)

        pick = min(rows, key=key) if is_low else max(rows, key=key)
        worst[m] = {**{k: pick[k] for k in keys}, m: pick[m]}
    return worst


def save_figure(fig: Any, path: str | Path) -> Path:
    """``fig`` written to ``path`` (PNG, its folder made) and closed."""
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def summarise(rows: list[dict[str, Any]], cfg: SweepConfig, plant: Plant,
              wall_s: float, workers: int = 1) -> dict[str, Any]:
    """Counts, the fraction inside the bounds, percentiles and the worst flights."""
    def stats(sel: list[dict[str, Any]]) -> dict[str, Any]:
        n_in = sum(r["inside"] for r in sel)
        out: dict[str, Any] = {
            "flights": len(sel), "inside": n_in,
            "fraction_inside": rounded(n_in / len(sel), 6) if sel else None,
            "violations": {v: sum(v in r["violations"] for r in sel)
                           for v in ("outside_box", "tilt", "floor")},
        }
        for m in METRICS:
            vals = np.array([np.nan if r[m] is None else r[m] for r in sel], float)
            out[m] = _percentiles(vals, low=(m == "min_flying_altitude_m"))
        lim: dict[str, dict[str, Any]] = {}
        for side in ("virtual", "slave"):
            names = sorted({n for r in sel for n in r["time_at_limits_s"][side]})
            lim[side] = {n: _percentiles(np.array(
                [r["time_at_limits_s"][side][n] or 0.0 for r in sel], float))
                for n in names}
        out["time_at_limits_s"] = lim
        return out

    worst = worst_flights(rows, METRICS, {"min_flying_altitude_m"})
    return {
        "pilots": cfg.pilots,
        "seeds": [cfg.seed, cfg.seed + cfg.pilots - 1],
        "delays_s": list(cfg.delays_s),
        "duration_s": cfg.duration_s,
        "settle_s": cfg.settle_s,
        "sticks": list(cfg.style.sticks),
        "burst_s": list(cfg.style.burst_s),
        "pause_s": list(cfg.style.pause_s),
        "bounds": {"max_outside_box_m": cfg.bounds.outside_max_m,
                   "max_tilt_deg": round(cfg.bounds.tilt_max_deg(plant.envelope), 3),
                   "min_flying_altitude_m": "> 0"},
        "envelope": {k: (round(v, 6) if isinstance(v, float) else v)
                     for k, v in asdict(plant.envelope).items()},
        "all": stats(rows),
        "by_delay": {f"{d:g}": stats([r for r in rows if r["delay_s"] == d])
                     for d in cfg.delays_s},
        "worst": worst,
        "outside_bounds": [{"seed": r["seed"], "delay_s": r["delay_s"],
                            "violations": r["violations"]} for r in rows if not r["inside"]],
        "wall_time_s": round(wall_s, 2),
        "flight_seconds_simulated": round(len(rows) * (cfg.duration_s + cfg.settle_s), 1),
        "workers": workers,
        "cpu_count": os.cpu_count(),
    }


def run_sweep(cfg: SweepConfig, plant: Plant, *, show_progress: bool = True,
              workers: int = 1) -> dict[str, Any]:
    """Every batch of pilots; returns ``{"flights": [...], "summary": {...}}``
    (:func:`fly_batches`, ``workers`` processes)."""
    from common.sim import kernels as kern

    if not kern.HAVE_NUMBA:
        raise RuntimeError("the envelope sweep needs the numba kernels (pip install numba; "
                           "unset QUADTELE_NO_NUMBA)")
    t0 = time.perf_counter()
    workers = max(1, min(int(workers), -(-cfg.pilots // cfg.batch)))
    rows = fly_batches(fly_batch, plant, cfg, show_progress=show_progress, workers=workers)
    return {"flights": rows, "summary": summarise(rows, cfg, plant,
                                                  time.perf_counter() - t0, workers)}


# --------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------
def histogram_panels(axes: Any, panels: Sequence[tuple[str, str, float | None]],
                     values: Callable[[str, float], list[float]],
                     delays: Sequence[float]) -> None:
    """One histogram per (metric key, label, bound or None) of ``panels`` on ``axes``,
    a series per delay (``values(key, delay)``), the bound drawn dashed."""
    for ax, (key, label, bound) in zip(axes, panels, strict=True):
        every = [v for d in delays for v in values(key, d)] + ([bound] if bound is not None
                                                              else [])
        lo, hi = (min(every), max(every)) if every else (0.0, 1.0)
        pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1.0)
        bins = np.linspace(lo - pad, hi + pad, 41)
        for d in delays:
            ax.hist(values(key, d), bins=bins, alpha=0.55, label=f"delay {1e3 * d:.0f} ms")
        if bound is not None:
            ax.axvline(bound, color="k", ls="--", lw=1, label="bound")
        ax.set_xlabel(label)
        ax.set_ylabel("flights")
        ax.legend(fontsize=8)


def plot_histograms(result: dict[str, Any], path: str | Path) -> Path:
    """Histograms of the flight metrics per delay, with the bounds drawn (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, s = result["flights"], result["summary"]
    delays = s["delays_s"]
    panels = [("max_outside_box_m", "max distance outside the box (m)",
               s["bounds"]["max_outside_box_m"]),
              ("max_tilt_deg", "max tilt (deg)", s["bounds"]["max_tilt_deg"]),
              ("min_flying_altitude_m", "min flying altitude (m)", 0.0),
              ("rms_error_m", "RMS error real - virtual (m)", None),
              ("max_error_m", "max error real - virtual (m)", None),
              ("slave_limits_s", "slave time at limits (s, summed over limits)", None)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    def values(key: str, d: float) -> list[float]:
        sel = [r for r in rows if r["delay_s"] == d]
        if key == "slave_limits_s":
            return [sum(x or 0.0 for x in r["time_at_limits_s"]["slave"].values())
                    for r in sel]
        return [r[key] for r in sel if r[key] is not None]

    histogram_panels(axes.ravel(), panels, values, delays)
    a = s["all"]
    fig.suptitle(f"{s['pilots']} beginner pilots x {len(delays)} delays, "
                 f"{s['duration_s']:g} s each ({'+'.join(s['sticks'])}): "
                 f"{a['inside']}/{a['flights']} inside the bounds")
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
def add_sweep_arguments(ap: argparse.ArgumentParser, *, out: str, duration_s: float,
                        batch: int) -> None:
    """The arguments every beginner sweep takes (pilots, delays, durations, seeds,
    batches, workers, sticks, config, figure, progress), with its own defaults."""
    ap.add_argument("--pilots", type=int, default=1000, help="number of pilots (seeds)")
    ap.add_argument("--out", default=out, help="result JSON")
    ap.add_argument("--fig", default=None, help="histogram figure (PNG)")
    ap.add_argument("--delays", default="0,0.25", help="link delays in s, comma-separated")
    ap.add_argument("--duration-s", type=float, default=duration_s, help="pilot flight time")
    ap.add_argument("--settle-s", type=float, default=3.0,
                    help="sticks centred at the end, the real drone catching up")
    ap.add_argument("--seed", type=int, default=0, help="first pilot seed")
    ap.add_argument("--batch", type=int, default=batch, help="pilots per batch")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes flying batches in parallel (default: one per core)")
    ap.add_argument("--sticks", choices=["all", "roll-pitch"], default="all",
                    help="all four sticks, or roll and pitch only")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value (TOML syntax)")
    ap.add_argument("--no-progress", action="store_true")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m lab.envelope",
        description="Offline flight-envelope sweep: seeded beginner pilots through the "
                    "virtual drone, the delay line, the slave's box guard and the bounded "
                    "slave law, batched on the kernels.")
    add_sweep_arguments(ap, out="build/envelope.json", duration_s=40.0, batch=125)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        delays = tuple(float(x) for x in args.delays.split(",") if x.strip())
        cfg = SweepConfig(pilots=args.pilots, delays_s=delays, duration_s=args.duration_s,
                          settle_s=args.settle_s, seed=args.seed, batch=args.batch,
                          style=ALL_FOUR if args.sticks == "all" else ROLL_PITCH_ONLY)
        plant = Plant.from_config(ConfigFile.load(args.config).with_overrides(args.set))
    except (ConfigError, ValueError) as exc:
        print(f"envelope: {exc}", file=sys.stderr)
        return 2
    result = run_sweep(cfg, plant, show_progress=not args.no_progress, workers=args.workers)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
    s = result["summary"]
    print(f"envelope: {out}: {s['all']['inside']}/{s['all']['flights']} flights inside "
          f"the bounds in {s['wall_time_s']:.1f} s")
    for d, st in s["by_delay"].items():
        print(f"  delay {d} s: inside {st['inside']}/{st['flights']}, "
              f"max outside {st['max_outside_box_m'].get('max')} m, "
              f"max tilt {st['max_tilt_deg'].get('max')} deg, "
              f"min altitude {st['min_flying_altitude_m'].get('min')} m, "
              f"RMS p50 {st['rms_error_m'].get('p50')} m, max error "
              f"{st['max_error_m'].get('max')} m")
    if args.fig:
        print(f"envelope: figure {plot_histograms(result, args.fig)}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
