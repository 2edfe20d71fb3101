"""A world of obstacles in the real frame R (z up, metres), read from a TOML file.

The slave alone knows its world (``python -m slave --world FILE``, ``[world] file``);
the master never reads it. The file holds ``[[obstacle]]`` tables and, for a random
world, one ``[random]`` table (docs/world.md)::

    name = "pillars"

    [[obstacle]]
    kind = "cylinder"         # a vertical cylinder: center (its centroid), radius, height
    center = [1.5, 0.0, 1.5]
    radius = 0.15
    height = 3.0

    [[obstacle]]
    kind = "box"              # a box: center, full size, optional yaw about z (degrees)
    center = [0.0, 2.0, 0.5]
    size = [2.0, 0.4, 1.0]
    yaw_deg = 30.0

    [random]                  # count more obstacles drawn from numpy's PCG64 at `seed`
    seed = 7
    count = 20

A world is checked against the room it stands in (the ``[workspace]`` box in R) and the
vehicle's start: a bad entry is refused with one line naming the file and the entry
(:class:`WorldError`): an unknown kind or key, a size or radius that is not > 0, an
obstacle outside the room, or one that overlaps the take-off column (the vertical
segment from the start to the take-off height, swept by the vehicle's radius).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from common.config.loader import ConfigError
from common.maths.quaternion import Array
from common.world.geometry import (
    O_SIZE,
    cast_rays,
    nearest_obstacle,
    nearest_wall,
    obstacle_distance,
    pack_box,
    pack_cylinder,
)

KINDS = ("box", "cylinder")
KEYS = {"box": ("kind", "center", "size", "yaw_deg"),
        "cylinder": ("kind", "center", "radius", "height")}
REQUIRED = {"box": ("center", "size"), "cylinder": ("center", "radius", "height")}
TOP_KEYS = ("name", "obstacle", "random")
RANDOM_KEYS = ("seed", "count", "kinds", "size_min_m", "size_max_m", "height_min_m",
               "height_max_m", "clearance_m")
RANDOM_DEFAULTS: dict[str, Any] = {
    "kinds": ["box", "cylinder"], "size_min_m": 0.2, "size_max_m": 0.8,
    "height_min_m": 0.5, "height_max_m": 3.0, "clearance_m": 0.5}
"""A ``[random]`` table's keys (``seed`` and ``count`` required) and the defaults of the
others: footprint edge or diameter in [size_min_m, size_max_m], standing on the floor
with a height in [height_min_m, height_max_m] (cut to the room), at least clearance_m
from the take-off column beyond the vehicle's radius."""
MAX_DRAWS_PER_OBSTACLE = 200


class WorldError(ConfigError):
    """A world file that cannot be flown, as one line naming the file and the entry."""


@dataclass(frozen=True)
class Obstacle:
    """One obstacle in R: a box (``size`` full edges, ``yaw_deg`` about z) or a vertical
    cylinder (``radius``, ``height``); ``center`` is its centroid."""

    kind: str
    center: tuple[float, float, float]
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    radius: float = 0.0
    height: float = 0.0

    def packed(self) -> Array:
        """Its row of :mod:`common.world.geometry`."""
        c = np.asarray(self.center, float)
        if self.kind == "box":
            return pack_box(c, np.asarray(self.size, float), math.radians(self.yaw_deg))
        return pack_cylinder(c, self.radius, self.height)

    def bounds(self) -> tuple[Array, Array]:
        """Its axis-aligned bounding box (lo, hi)."""
        c = np.asarray(self.center, float)
        if self.kind == "box":
            a = math.radians(self.yaw_deg)
            hx, hy, hz = (0.5 * s for s in self.size)
            ex = abs(math.cos(a)) * hx + abs(math.sin(a)) * hy
            ey = abs(math.sin(a)) * hx + abs(math.cos(a)) * hy
            e = np.array([ex, ey, hz])
        else:
            e = np.array([self.radius, self.radius, 0.5 * self.height])
        return c - e, c + e

    def describe(self) -> str:
        return f"{self.kind} at {[round(v, 3) for v in self.center]}"


@dataclass(frozen=True)
class World:
    """The obstacles and the room (lo, hi) in R; distances and ray casts against both.

    A plain object: ``World.load(path, room_lo, room_hi)`` in a notebook, then
    :meth:`distances` or :meth:`cast`.
    """

    name: str
    obstacles: tuple[Obstacle, ...]
    room_lo: tuple[float, float, float]
    room_hi: tuple[float, float, float]
    path: str = ""
    seed: int | None = None
    _packed: Array = field(default_factory=lambda: np.zeros((0, O_SIZE)), compare=False,
                           repr=False)

    @classmethod
    def empty(cls, room_lo: ArrayLike, room_hi: ArrayLike) -> World:
        """The room alone (``[world] file = ""``)."""
        return cls.of("empty", (), room_lo, room_hi)

    @classmethod
    def of(cls, name: str, obstacles: tuple[Obstacle, ...], room_lo: ArrayLike,
           room_hi: ArrayLike,
           path: str = "", seed: int | None = None) -> World:
        packed = (np.stack([o.packed() for o in obstacles]) if obstacles
                  else np.zeros((0, O_SIZE)))
        return cls(name, obstacles, _vec3(room_lo), _vec3(room_hi), path, seed, packed)

    @classmethod
    def load(cls, path: str | Path, room_lo: ArrayLike, room_hi: ArrayLike, *,
             start: ArrayLike = (0.0, 0.0, 0.0), climb_to_m: float = 1.0, radius_m: float = 0.0,
             seed: int | None = None) -> World:
        """Read and check a world file (module docstring); ``seed`` replaces the file's
        ``[random] seed`` when given."""
        return load_world(path, room_lo, room_hi, start=start, climb_to_m=climb_to_m,
                          radius_m=radius_m, seed=seed)

    @cached_property
    def packed(self) -> Array:
        """The obstacle rows (n, O_SIZE) for the kernels."""
        return self._packed

    @cached_property
    def lo(self) -> Array:
        return np.asarray(self.room_lo, float)

    @cached_property
    def hi(self) -> Array:
        return np.asarray(self.room_hi, float)

    def distances(self, p: ArrayLike) -> tuple[float, float, int]:
        """(distance to the nearest obstacle, to the nearest wall or the ceiling, index
        of that obstacle or −1) from the point ``p`` (negative: inside)."""
        n = np.empty(3)
        x, y, z = (float(v) for v in np.asarray(p, float))
        d_obs, k = nearest_obstacle(self.packed, x, y, z, n)
        d_wall = nearest_wall(self.lo, self.hi, x, y, z, n)
        return float(d_obs), float(d_wall), int(k)

    def cast(self, origins: ArrayLike, dirs: ArrayLike, room: bool = True) -> Array:
        """Distance along each unit ray (origins (n, 3) or (3,), dirs (n, 3)) to the first
        surface: an obstacle, or the room's walls, ceiling and floor (``room``)."""
        dirs = np.ascontiguousarray(dirs, float)
        o = np.broadcast_to(np.asarray(origins, float), dirs.shape)
        out = np.empty(len(dirs))
        cast_rays(self.packed, self.lo, self.hi, room, np.ascontiguousarray(o), dirs, out)
        return out


def _vec3(v: Any) -> tuple[float, float, float]:
    a = [float(x) for x in np.asarray(v, float).ravel()]
    return (a[0], a[1], a[2])


def resolve_world_path(name: str | Path, config_dir: Path) -> Path:
    """A world file as given (absolute, or relative to the current directory), else
    relative to the shipped configuration directory (``worlds/pillars.toml``)."""
    p = Path(name)
    if p.is_absolute() or p.exists():
        return p
    return config_dir / p if (config_dir / p).exists() else p


def load_world(path: str | Path, room_lo: ArrayLike, room_hi: ArrayLike, *,
               start: ArrayLike = (0.0, 0.0, 0.0), climb_to_m: float = 1.0,
               radius_m: float = 0.0, seed: int | None = None) -> World:
    """See :meth:`World.load`."""
    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise WorldError(f"world file not found: {where}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(f"world file {where} cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(f"world file {where} is not valid TOML: {exc}") from None
    _check_keys(where, "the file", data, TOP_KEYS)
    lo, hi = np.asarray(room_lo, float), np.asarray(room_hi, float)
    column = _Column(np.asarray(start, float), climb_to_m, radius_m)
    name = data.get("name", Path(where).stem)
    if not isinstance(name, str):
        raise WorldError(f"world {where}: name must be a string, got {name!r}")
    tables = data.get("obstacle", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise WorldError(f"world {where}: obstacle must be [[obstacle]] tables")
    obstacles = []
    for i, t in enumerate(tables, start=1):
        o = _obstacle(where, i, t)
        _place(where, f"obstacle {i} ({o.describe()})", o, lo, hi, column)
        obstacles.append(o)
    used_seed = None
    if "random" in data:
        rnd, used_seed = _random(where, data["random"], seed, lo, hi, column,
                                 first=len(obstacles) + 1)
        obstacles += rnd
    return World.of(name, tuple(obstacles), lo, hi, where, used_seed)


def _check_keys(where: str, entry: str, table: dict[str, Any], valid: tuple[str, ...]) -> None:
    for k in table:
        if k not in valid:
            best = difflib.get_close_matches(k, valid, n=1, cutoff=0.6)
            hint = f"; did you mean {best[0]}?" if best else f"; valid: {', '.join(valid)}"
            raise WorldError(f"world {where}: {entry}: unknown key {k!r}{hint}")


def _number(where: str, entry: str, t: dict[str, Any], key: str, *,
            positive: bool = True) -> float:
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise WorldError(f"world {where}: {entry}: {key} must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise WorldError(f"world {where}: {entry}: {key} must be > 0, got {v!r}")
    return float(v)


def _triple(where: str, entry: str, t: dict[str, Any], key: str, *,
            positive: bool) -> tuple[float, float, float]:
    v = t[key]
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(x, int | float) and not isinstance(x, bool)
                       and math.isfinite(x) for x in v)):
        raise WorldError(f"world {where}: {entry}: {key} must be 3 finite numbers, got {v!r}")
    if positive and not all(x > 0 for x in v):
        raise WorldError(f"world {where}: {entry}: {key} must have every entry > 0, got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _obstacle(where: str, i: int, t: dict[str, Any]) -> Obstacle:
    kind = t.get("kind")
    entry = f"obstacle {i}"
    if kind not in KINDS:
        raise WorldError(f"world {where}: {entry}: unknown kind {kind!r}; kinds: "
                         f"{', '.join(KINDS)}")
    entry = f"obstacle {i} ({kind})"
    _check_keys(where, entry, t, KEYS[kind])
    for k in REQUIRED[kind]:
        if k not in t:
            raise WorldError(f"world {where}: {entry}: {k} is missing")
    center = _triple(where, entry, t, "center", positive=False)
    if kind == "box":
        yaw = _number(where, entry, t, "yaw_deg", positive=False) if "yaw_deg" in t else 0.0
        return Obstacle("box", center, size=_triple(where, entry, t, "size", positive=True),
                        yaw_deg=yaw)
    return Obstacle("cylinder", center, radius=_number(where, entry, t, "radius"),
                    height=_number(where, entry, t, "height"))


@dataclass(frozen=True)
class _Column:
    """The take-off column: the start and the climb above it, swept by the radius."""

    start: Array
    climb_to_m: float
    radius_m: float

    def clearance(self, o: Obstacle) -> float:
        """Distance from the column's axis segment to the obstacle, less the radius."""
        row = o.packed()[None]
        n = np.empty(3)
        p0, z1 = self.start, self.start[2] + self.climb_to_m
        best = math.inf
        for z in np.linspace(p0[2], z1, 41):  # 2.5 cm steps over a 1 m climb
            best = min(best, obstacle_distance(row, 0, p0[0], p0[1], float(z), n))
        return best - self.radius_m


def _place(where: str, entry: str, o: Obstacle, lo: Array, hi: Array, column: _Column,
           clearance_m: float = 0.0) -> None:
    blo, bhi = o.bounds()
    if np.any(blo < lo - 1e-9) or np.any(bhi > hi + 1e-9):
        raise WorldError(f"world {where}: {entry}: outside the room {lo.tolist()}..."
                         f"{hi.tolist()} (R frame), bounds {blo.round(3).tolist()}..."
                         f"{bhi.round(3).tolist()}")
    c = column.clearance(o)
    if c <= clearance_m:
        raise WorldError(f"world {where}: {entry}: overlaps the start: within "
                         f"{column.radius_m + clearance_m:g} m of the take-off column above "
                         f"{column.start.tolist()} (clearance {c + column.radius_m:.3f} m)")


def _random(where: str, t: Any, seed: int | None, lo: Array, hi: Array, column: _Column,
            first: int) -> tuple[list[Obstacle], int]:
    """The ``[random]`` table's obstacles: drawn from ``numpy.random.default_rng(seed)``
    one after another, each redrawn until it fits the room and clears the column (at
    most :data:`MAX_DRAWS_PER_OBSTACLE` draws each). The same seed gives the same world."""
    entry = "[random]"
    if not isinstance(t, dict):
        raise WorldError(f"world {where}: random must be a table")
    _check_keys(where, entry, t, RANDOM_KEYS)
    for k in ("seed", "count"):
        if k not in t:
            raise WorldError(f"world {where}: {entry}: {k} is missing")
    v = {**RANDOM_DEFAULTS, **t}
    for k in ("seed", "count"):
        if isinstance(v[k], bool) or not isinstance(v[k], int) or v[k] < 0:
            raise WorldError(f"world {where}: {entry}: {k} must be an integer >= 0, "
                             f"got {v[k]!r}")
    kinds = v["kinds"]
    if not isinstance(kinds, list) or not kinds or any(k not in KINDS for k in kinds):
        raise WorldError(f"world {where}: {entry}: kinds must be a list of "
                         f"{', '.join(KINDS)}, got {kinds!r}")
    smin, smax, hmin, hmax, clear = (_number(where, entry, v, k, positive=k != "clearance_m")
                                     for k in ("size_min_m", "size_max_m", "height_min_m",
                                               "height_max_m", "clearance_m"))
    if smin > smax or hmin > hmax:
        raise WorldError(f"world {where}: {entry}: need size_min_m <= size_max_m and "
                         f"height_min_m <= height_max_m")
    used = int(v["seed"]) if seed is None else int(seed)
    rng = np.random.default_rng(used)
    out: list[Obstacle] = []
    for i in range(first, first + int(v["count"])):
        for _ in range(MAX_DRAWS_PER_OBSTACLE):
            kind = str(kinds[int(rng.integers(len(kinds)))])
            h = min(float(rng.uniform(hmin, hmax)), float(hi[2] - lo[2]))
            s = rng.uniform(smin, smax, size=2)
            x, y = rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1])
            c = (float(x), float(y), float(lo[2] + h / 2))
            o = (Obstacle("box", c, size=(float(s[0]), float(s[1]), h),
                          yaw_deg=float(rng.uniform(0, 180)))
                 if kind == "box" else Obstacle("cylinder", c, radius=float(s[0] / 2),
                                                height=h))
            try:
                _place(where, f"obstacle {i}", o, lo, hi, column, clear)
            except WorldError:
                continue
            out.append(o)
            break
        else:
            raise WorldError(f"world {where}: {entry}: obstacle {i} did not fit the room "
                             f"in {MAX_DRAWS_PER_OBSTACLE} draws (seed {used}); fewer or "
                             f"smaller obstacles")
    return out, used
