"""An emulated range sensor on the drone: beams in the body frame, ray-cast against a world.

A :class:`RangeSensor` holds its beams as unit vectors b_i in the body frame of R (x
forward, y left, z up) with a per-beam range limit and a *phase* in [0, 1) of the
scan period: a spinning scanner measures azimuth α at phase α/360°, a ranger measures at
phase 0. At each beam's sample time the beam points along d_i = L_q(b_i) (2.46) from
the vehicle's position ξ and returns

    r_i = t_i + n_i,  n_i ~ N(0, σ²)      when range_min ≤ t_i ≤ range_max,
    r_i = inf                             when nothing is within range_max (no return),
    r_i = NaN                             below range_min, or dropped (probability p),

t_i the distance to the first surface (:meth:`common.world.world.World.cast`). Used two
ways:

* ``sensor.scan(x)``: every beam at one state x (a notebook, a test);
* ``sensor.advance(t_s, x)`` from a control loop: the beams whose sample times fell since
  the last call are cast at the current pose, so a 2880-beam scan at 10 Hz costs the
  500 Hz loop ~58 rays a tick instead of one long tick every 50; a completed scan is
  returned (each beam with its own time, origin and direction: the motion during the
  scan does not smear it).

Presets (:data:`PRESETS`): ``lidar16`` (a 16-channel 360° scanning LIDAR of the
Velodyne VLP-16 class: ±15° in 2° steps, 2° azimuth), ``scan2d`` (a 2D 360° scanner,
1°, plus one ranger up, one down and a down-looking cone of 24 around it:
:func:`down_cone`), ``multiranger`` (5 rangers, front, back, left,
right and up, 4 m: the Crazyflie multi-ranger deck's layout). ``[sensor] preset = "auto"``
(the default) is :data:`AUTO_PRESET` with a ``[world] file``, off without one
(:meth:`SensorConfig.resolved`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from common.config import Section, param, read_config
from common.maths.quaternion import Array
from common.models.state import POS, QUAT
from common.world.geometry import sense_beams
from common.world.world import World

SENSOR_PRESETS = ("auto", "off", "lidar16", "scan2d", "multiranger")
AUTO_PRESET = "scan2d"
"""The preset of ``preset = "auto"`` with a world file: the sensor of the flights among
obstacles (a pilot slamming the sticks for 60 s in the pillars world at 250 ms collided
4 s after take-off with the sensor off, not at all with it)."""


@dataclass(frozen=True)
class SensorSpec:
    """What a sensor is: its beams and their limits (one preset, adjusted by ``[sensor]``).

    ``scanning``: the horizontal beams sweep the azimuth once per period (phase α/360°);
    otherwise every beam samples at the start of the period. ``channels_deg``: the
    elevations of a scanner's channels; ``azimuth_step_deg`` its azimuth resolution;
    ``rangers``: fixed beams (unit vectors in the body frame) with their own range
    limit, sampled at phase 0.
    """

    name: str
    rate_hz: float
    range_min_m: float
    range_max_m: float
    noise_std_m: float
    dropout: float
    scanning: bool = True
    channels_deg: tuple[float, ...] = ()
    azimuth_step_deg: float = 1.0
    rangers: tuple[tuple[float, float, float], ...] = ()
    ranger_max_m: float = 4.0

    def __post_init__(self) -> None:
        # the rangers as float32 values, as a scan's description carries them (PROTOCOL.md
        # §3): the master rebuilds exactly the beams the slave casts
        object.__setattr__(self, "rangers", tuple(
            tuple(float(v) for v in np.asarray(r, np.float32)) for r in self.rangers))

    def beams(self) -> tuple[Array, Array, Array]:
        """(unit vectors (n, 3) in the body frame, range limits (n,), phases (n,)),
        sorted by phase."""
        dirs, limits, phases = [], [], []
        if self.channels_deg:
            n_az = max(1, round(360.0 / self.azimuth_step_deg))
            for j in range(n_az):
                az = 2 * math.pi * j / n_az
                for el_deg in self.channels_deg:
                    el = math.radians(el_deg)
                    dirs.append((math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                                 math.sin(el)))
                    limits.append(self.range_max_m)
                    phases.append(j / n_az if self.scanning else 0.0)
        for v in self.rangers:
            u = np.asarray(v, float)
            dirs.append(tuple(u / np.linalg.norm(u)))
            limits.append(min(self.ranger_max_m, self.range_max_m))
            phases.append(0.0)
        order = np.argsort(np.asarray(phases), kind="stable")
        return (np.asarray(dirs, float)[order], np.asarray(limits, float)[order],
                np.asarray(phases, float)[order])


_FRONT, _BACK, _LEFT, _RIGHT = (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0)
_UP, _DOWN = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)


def down_cone(angles_deg: tuple[float, ...], azimuths: int
              ) -> tuple[tuple[float, float, float], ...]:
    """Rangers in rings around the body's −z: ``azimuths`` beams at each angle of
    ``angles_deg`` from it, every other ring turned half an azimuth step (the zones of a
    multi-zone time-of-flight sensor looking down, e.g. the VL53L5CX class)."""
    out = []
    for k, a in enumerate(angles_deg):
        t = math.radians(a)
        for j in range(azimuths):
            az = 2 * math.pi * (j + 0.5 * (k % 2)) / azimuths
            out.append((math.sin(t) * math.cos(az), math.sin(t) * math.sin(az), -math.cos(t)))
    return tuple(out)


#: scan2d's down-looking cone: rings of 8 at 20°, 40° and 70° from the body's −z
#: (docs/world.md, "The offline avoidance sweep"): the single down ray missed the tops the
#: sphere overlaps; the 70° ring, 20° below the horizontal, sees ahead the tops just below
#: the drone that the level scan passes over (δ below, ≈ 2.7 δ out)
SCAN2D_CONE_DEG, SCAN2D_CONE_AZIMUTHS = (20.0, 40.0, 70.0), 8

PRESETS: dict[str, SensorSpec] = {
    # Velodyne VLP-16 class: 16 channels over ±15° (2° apart), 360°; here 2° azimuth at
    # 10 Hz (the VLP-16 does 0.2°: 10x the rays, 300 000 points/s), ±3 cm accuracy.
    "lidar16": SensorSpec("lidar16", rate_hz=10.0, range_min_m=0.3, range_max_m=30.0,
                          noise_std_m=0.03, dropout=0.0,
                          channels_deg=tuple(-15.0 + 2.0 * i for i in range(16)),
                          azimuth_step_deg=2.0),
    # a 2D 360° scanner (1°, 0.15-12 m: the RPLIDAR A-series class) with a ranger up, one
    # down and a down-looking cone of 24 (time-of-flight, 4 m: multi-zone sensors of the
    # VL53L5CX class)
    "scan2d": SensorSpec("scan2d", rate_hz=10.0, range_min_m=0.15, range_max_m=12.0,
                         noise_std_m=0.01, dropout=0.0, channels_deg=(0.0,),
                         azimuth_step_deg=1.0,
                         rangers=(_UP, _DOWN, *down_cone(SCAN2D_CONE_DEG,
                                                         SCAN2D_CONE_AZIMUTHS)),
                         ranger_max_m=4.0),
    # the Crazyflie multi-ranger deck's layout: 5 time-of-flight rangers, 4 m
    "multiranger": SensorSpec("multiranger", rate_hz=20.0, range_min_m=0.02,
                              range_max_m=4.0, noise_std_m=0.01, dropout=0.0, scanning=False,
                              rangers=(_FRONT, _BACK, _LEFT, _RIGHT, _UP), ranger_max_m=4.0),
}
"""The sensor presets of ``[sensor] preset``."""


@dataclass(frozen=True)
class SensorConfig:
    """``[sensor]``: the emulated range sensor on the slave's drone (docs/world.md).

    A preset, and every other key adjusts it: a negative value keeps the preset's."""

    preset: str = param("auto", choices=SENSOR_PRESETS,
                        doc='"auto" (scan2d with a [world] file, else off), "off", '
                            '"lidar16", "scan2d" or "multiranger"')
    rate_hz: float = param(-1.0, le=500.0, doc="scans per second (< 0: the preset's)")
    range_min_m: float = param(-1.0, doc="nearer returns are invalid (< 0: the preset's)")
    range_max_m: float = param(-1.0, doc="no return beyond (< 0: the preset's)")
    noise_std_m: float = param(-1.0, doc="Gaussian range noise σ (< 0: the preset's)")
    dropout: float = param(-1.0, lt=1.0, doc="probability of a lost return (< 0: the preset's)")
    azimuth_step_deg: float = param(-1.0, le=90.0,
                                    doc="a scanner's azimuth resolution (< 0: the preset's)")
    seed: int = param(0, ge=0, doc="seed of the noise and the dropouts")
    budget_bytes_per_s: float = param(
        40000.0, ge=0.0, doc="scan bytes per second the slave may send down the link "
                             "(whole scans are left out beyond it; 0: scans stay in the slave)")

    @classmethod
    def from_section(cls, sec: Section) -> SensorConfig:
        c = read_config(cls, sec)
        for key in ("rate_hz", "azimuth_step_deg"):
            if getattr(c, key) == 0.0:
                raise sec.fail(key, "must be > 0 (or < 0 for the preset's), got 0")
        return c

    def resolved(self, world_file: bool) -> SensorConfig:
        """This section with ``preset = "auto"`` resolved: :data:`AUTO_PRESET` when a
        world file is given, "off" when not (the empty box); any other preset as is."""
        if self.preset != "auto":
            return self
        return replace(self, preset=AUTO_PRESET if world_file else "off")

    def spec(self) -> SensorSpec | None:
        """The preset with this section's adjustments (None when off); "auto" must be
        :meth:`resolved` first."""
        if self.preset == "auto":
            raise RuntimeError('[sensor] preset "auto": resolve it against the world first '
                               '(SensorConfig.resolved)')
        if self.preset == "off":
            return None
        s = PRESETS[self.preset]
        changes = {k: getattr(self, k) for k in ("rate_hz", "range_min_m", "range_max_m",
                                                 "noise_std_m", "dropout", "azimuth_step_deg")
                   if getattr(self, k) >= 0.0}
        s = replace(s, **changes)
        if s.range_min_m >= s.range_max_m:
            raise ValueError(f"[sensor]: range_min_m ({s.range_min_m:g}) must be < "
                             f"range_max_m ({s.range_max_m:g})")
        return s


@dataclass(frozen=True)
class Scan:
    """One completed scan: per beam its sample time (s), origin and unit direction in R,
    its body-frame beam and its range (m; inf: no return, NaN: invalid or dropped);
    ``attitudes_r``: the vehicle's attitude q_r (body → R) at each beam's sample (n, 4),
    what the link sends with the scan (None where unknown); ``limits_m``: each beam's range
    limit (m), how far a beam without a return saw nothing (None: unknown, unbounded)."""

    index: int
    t_s: Array
    origins_r: Array
    directions_r: Array
    beams_body: Array
    ranges_m: Array
    compute_s: float = 0.0
    attitudes_r: Array | None = None
    limits_m: Array | None = None

    @property
    def valid(self) -> Array:
        """Beams with a return."""
        return np.isfinite(self.ranges_m)

    def points_r(self) -> Array:
        """The returns as points in R (m, 3)."""
        v = np.flatnonzero(self.valid)
        r = self.ranges_m[v].reshape(-1, 1)
        return np.asarray(self.origins_r[v] + self.directions_r[v] * r)


@dataclass
class SensorStats:
    """What the sensor did: scans completed, rays cast, returns, compute time per scan."""

    scans: int = 0
    rays: int = 0
    returns: int = 0
    compute_s: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        c = np.asarray(self.compute_s) * 1e3
        return {"scans": self.scans, "rays": self.rays, "returns": self.returns,
                "compute_ms_per_scan_p50": round(float(np.median(c)), 4) if len(c) else None,
                "compute_ms_per_scan_max": round(float(c.max()), 4) if len(c) else None}


class RangeSensor:
    """A range sensor of spec ``spec`` on a vehicle flying in ``world`` (module docstring).

    The noise and the dropouts of a scan are drawn when it starts, from
    ``numpy.random.default_rng(seed)``: the same seed and poses give the same scans."""

    MAX_KEPT_TIMES = 100_000

    def __init__(self, spec: SensorSpec, world: World, seed: int = 0) -> None:
        self.spec = spec
        self.world = world
        self.beams, self.limits, self.phases = spec.beams()
        self.period_s = 1.0 / spec.rate_hz
        self.stats = SensorStats()
        self._rng = np.random.default_rng(seed)
        n = len(self.beams)
        self._t = np.full(n, np.nan)
        self._o = np.zeros((n, 3))
        self._d = np.zeros((n, 3))
        self._r = np.full(n, np.nan)
        self._q = np.zeros((n, 4))
        self._noise, self._lost = self._draw()
        self._cost_s = 0.0
        self._t0: float | None = None
        self._done = 0  # beams of the current scan already cast

    @property
    def rays_per_scan(self) -> int:
        return len(self.beams)

    def scan(self, x: Array, t_s: float = 0.0) -> Scan:
        """Every beam at the state ``x`` (13,) at once."""
        t0 = time.perf_counter()
        self._cast(x, t_s, 0, len(self.beams))
        return self._complete(time.perf_counter() - t0)

    def advance(self, t_s: float, x: Array) -> Scan | None:
        """Cast the beams whose sample time is ≤ ``t_s`` at the pose ``x``; the scan they
        complete, if any (a late call casts what it owes, at most one scan)."""
        if self._t0 is None:
            self._t0 = t_s
        phase = (t_s - self._t0) / self.period_s
        n = len(self.beams)
        upto = n if phase >= 1.0 else int(np.searchsorted(self.phases, phase, side="right"))
        if upto > self._done:
            t0 = time.perf_counter()
            self._cast(x, t_s, self._done, upto)
            self._done = upto
            self._cost_s += time.perf_counter() - t0
        if self._done < n:
            return None
        out = self._complete(self._cost_s)
        self._t0 += self.period_s * max(1.0, math.floor(phase))
        self._done, self._cost_s = 0, 0.0
        return out

    def _draw(self) -> tuple[Array, NDArray[np.bool_]]:
        n, s = len(self.beams), self.spec
        noise = self._rng.normal(0.0, s.noise_std_m, n) if s.noise_std_m > 0 else np.zeros(n)
        lost = (self._rng.random(n) < s.dropout) if s.dropout > 0 else np.zeros(n, np.bool_)
        return noise, lost

    def _cast(self, x: Array, t_s: float, i0: int, i1: int) -> None:
        w = self.world
        sense_beams(w.packed, w.lo, w.hi, self.beams, self.limits, i0, i1,
                    np.ascontiguousarray(x[QUAT], float), np.ascontiguousarray(x[POS], float),
                    float(t_s), self._noise, self._lost, self.spec.range_min_m,
                    self._t, self._o, self._d, self._r)
        self._q[i0:i1] = x[QUAT]

    def _complete(self, cost_s: float) -> Scan:
        out = Scan(self.stats.scans, self._t.copy(), self._o.copy(), self._d.copy(),
                   self.beams, self._r.copy(), cost_s, self._q.copy(), self.limits)
        st = self.stats
        st.scans += 1
        st.rays += len(out.ranges_m)
        st.returns += int(out.valid.sum())
        if len(st.compute_s) < self.MAX_KEPT_TIMES:
            st.compute_s.append(cost_s)
        self._noise, self._lost = self._draw()
        return out
