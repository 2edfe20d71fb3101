"""Top views of the virtual workspace drawn with numpy (thesis Fig. 3.5 B and C).

Pure functions: no viser, no threads. A top view looks down −y onto the x–z plane of
V. The image convention, chosen so that the picture is the view from above (not a
mirror image) of the right-handed frame V with y up:

* image columns grow with **+x** (x to the right),
* image rows grow with **+z** (z downwards on the screen),

so (col, row) = s·(x − c_x, z − c_z) + N/2 with s pixels per metre and (c_x, c_z)
the ground point at the image centre. :class:`TopViewWindow` holds that mapping; the
small axis key in the top-left corner of every image repeats it.

(B) follows the vehicle (:meth:`TopViewWindow.following`), (C) shows the whole
workspace (:meth:`TopViewWindow.fitting`). :func:`render_top_view` draws the room
walls, obstacles, a 1 m grid, the reference path, both trails, the click-to-fly
target, the phantom (translucent orange disc) and the virtual drone (blue disc),
each with a heading arrow (body +x projected on the floor), and a scale bar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.control.workspace import Box, Workspace
from common.maths.quaternion import Array, qrotate

Image = NDArray[np.uint8]
RGB = tuple[int, int, int]

VIRTUAL_RGB: RGB = (28, 100, 220)
PHANTOM_RGB: RGB = (255, 128, 0)
PREDICTED_RGB: RGB = (120, 60, 235)
"""The predicted phantom (the real drone now, design §9): violet, drawn as an outline."""
TARGET_RGB: RGB = (200, 0, 160)
REFERENCE_RGB: RGB = (90, 170, 90)
WALL_RGB: RGB = (50, 55, 65)
OBSTACLE_RGB: RGB = (170, 120, 85)
FLOOR_RGB: RGB = (250, 250, 248)
OUTSIDE_RGB: RGB = (214, 218, 224)
GRID_RGB: RGB = (222, 224, 228)
TEXT_RGB: RGB = (30, 30, 35)
MAP_UNKNOWN_RGB: RGB = (172, 178, 190)
"""The map's unknown space (hatched, over the floor): the beams never reached it."""
MAP_OCCUPIED_RGB: RGB = (40, 44, 60)
"""The map's occupied columns. Known-free space is the plain floor."""
MAP_HATCH_PX = 6

BODY_FORWARD: Array = np.array([1.0, 0.0, 0.0])
"""Body axis drawn as the heading (pitch θ about k tilts it; (3.3))."""


# -- the mapping ---------------------------------------------------------------------
@dataclass(frozen=True)
class TopViewWindow:
    """A square window of the floor: centre (c_x, c_z), side ``span_m``, ``size_px``."""

    center_xz: tuple[float, float]
    span_m: float
    size_px: int

    @property
    def px_per_m(self) -> float:
        return self.size_px / self.span_m

    @classmethod
    def fitting(cls, room: Box, size_px: int, margin: float = 0.06) -> TopViewWindow:
        """The fixed view (C): the whole room with a small margin around it."""
        span = float(max(room.size[0], room.size[2])) * (1.0 + 2.0 * margin)
        c = room.center
        return cls((float(c[0]), float(c[2])), span, size_px)

    @classmethod
    def following(cls, position_v: ArrayLike, span_m: float, size_px: int) -> TopViewWindow:
        """The following view (B): centred on the vehicle."""
        p = np.asarray(position_v, dtype=np.float64)
        return cls((float(p[0]), float(p[2])), span_m, size_px)

    def to_pixel(self, points_v: ArrayLike) -> Array:
        """V points (..., 3) → continuous pixel coordinates (..., 2) as (col, row).

        Pixel (col, row) = (i, j) covers [i, i+1) × [j, j+1); ``floor`` gives its index.
        """
        p = np.asarray(points_v, dtype=np.float64)
        s = self.px_per_m
        half = 0.5 * self.size_px
        col = (p[..., 0] - self.center_xz[0]) * s + half
        row = (p[..., 2] - self.center_xz[1]) * s + half
        return np.stack((col, row), axis=-1)

    def pixel_index(self, point_v: ArrayLike) -> tuple[int, int]:
        """(row, col) array index of the pixel containing a V point."""
        c, r = self.to_pixel(point_v)
        return math.floor(r), math.floor(c)


# -- raster primitives (all in place on an (H, W, 3) uint8 image) -----------------------
def _blend(img: Image, rows: slice, cols: slice, mask: NDArray[np.float64], color: RGB,
           alpha: float = 1.0) -> None:
    if mask.size == 0:
        return
    a = (np.clip(mask, 0.0, 1.0) * alpha).astype(np.float32)[..., None]
    region = img[rows, cols].astype(np.float32)
    region += (np.asarray(color, dtype=np.float32) - region) * a
    img[rows, cols] = (region + 0.5).astype(np.uint8)


def _bbox(img: Image, c0: float, r0: float, c1: float, r1: float
          ) -> tuple[slice, slice, Array, Array] | None:
    h, w = img.shape[:2]
    i0, i1 = max(math.floor(min(c0, c1)), 0), min(math.ceil(max(c0, c1)) + 1, w)
    j0, j1 = max(math.floor(min(r0, r1)), 0), min(math.ceil(max(r0, r1)) + 1, h)
    if i0 >= i1 or j0 >= j1:
        return None
    cc, rr = np.meshgrid(np.arange(i0, i1) + 0.5, np.arange(j0, j1) + 0.5)
    return slice(j0, j1), slice(i0, i1), cc, rr


def fill_rect(img: Image, c0: float, r0: float, c1: float, r1: float, color: RGB,
              alpha: float = 1.0) -> None:
    """Fill the pixels whose centres lie in [c0, c1] × [r0, r1]."""
    h, w = img.shape[:2]
    i0 = max(math.ceil(min(c0, c1) - 0.5), 0)
    i1 = min(math.floor(max(c0, c1) - 0.5) + 1, w)
    j0 = max(math.ceil(min(r0, r1) - 0.5), 0)
    j1 = min(math.floor(max(r0, r1) - 0.5) + 1, h)
    if i0 >= i1 or j0 >= j1:
        return
    if alpha >= 1.0:
        img[j0:j1, i0:i1] = color
        return
    region = img[j0:j1, i0:i1].astype(np.float32)
    region += (np.asarray(color, dtype=np.float32) - region) * np.float32(alpha)
    img[j0:j1, i0:i1] = (region + 0.5).astype(np.uint8)


def draw_rect_outline(img: Image, c0: float, r0: float, c1: float, r1: float, color: RGB,
                      half_width: float = 1.0) -> None:
    """Axis-aligned rectangle outline, ``half_width`` pixels either side of each edge."""
    hw = half_width
    fill_rect(img, c0 - hw, r0 - hw, c1 + hw, r0 + hw, color)
    fill_rect(img, c0 - hw, r1 - hw, c1 + hw, r1 + hw, color)
    fill_rect(img, c0 - hw, r0 - hw, c0 + hw, r1 + hw, color)
    fill_rect(img, c1 - hw, r0 - hw, c1 + hw, r1 + hw, color)


def draw_disc(img: Image, center: ArrayLike, radius: float, color: RGB,
              alpha: float = 1.0) -> None:
    """Anti-aliased filled disc; ``center`` = (col, row)."""
    c, r = (float(v) for v in np.asarray(center)[:2])
    bb = _bbox(img, c - radius - 1, r - radius - 1, c + radius + 1, r + radius + 1)
    if bb is None:
        return
    rows, cols, cc, rr = bb
    d = np.hypot(cc - c, rr - r)
    _blend(img, rows, cols, radius + 0.5 - d, color, alpha)


def shade(color: RGB, k: float) -> RGB:
    """``color`` darkened (k < 1) or lightened (k > 1, clipped at 255)."""
    r, g, b = (min(255, int(k * c)) for c in color)
    return (r, g, b)


def draw_ring(img: Image, center: ArrayLike, radius: float, color: RGB,
              width: float = 1.5, alpha: float = 1.0) -> None:
    c, r = (float(v) for v in np.asarray(center)[:2])
    bb = _bbox(img, c - radius - width, r - radius - width, c + radius + width,
               r + radius + width)
    if bb is None:
        return
    rows, cols, cc, rr = bb
    d = np.abs(np.hypot(cc - c, rr - r) - radius)
    _blend(img, rows, cols, 0.5 * width + 0.5 - d, color, alpha)


def draw_line(img: Image, p0: ArrayLike, p1: ArrayLike, color: RGB, width: float = 1.5,
              alpha: float = 1.0) -> None:
    """Anti-aliased thick segment between pixel points (col, row)."""
    a = np.asarray(p0, dtype=np.float64)[:2]
    b = np.asarray(p1, dtype=np.float64)[:2]
    pad = 0.5 * width + 1.0
    bb = _bbox(img, min(a[0], b[0]) - pad, min(a[1], b[1]) - pad, max(a[0], b[0]) + pad,
               max(a[1], b[1]) + pad)
    if bb is None:
        return
    rows, cols, cc, rr = bb
    ab = b - a
    L2 = float(ab @ ab)
    if L2 < 1e-12:
        t = np.zeros_like(cc)
    else:
        t = np.clip(((cc - a[0]) * ab[0] + (rr - a[1]) * ab[1]) / L2, 0.0, 1.0)
    d = np.hypot(cc - (a[0] + t * ab[0]), rr - (a[1] + t * ab[1]))
    _blend(img, rows, cols, 0.5 * width + 0.5 - d, color, alpha)


def draw_polyline(img: Image, pts: ArrayLike, color: RGB, width: float = 1.5,
                  alpha: float = 1.0, closed: bool = False) -> None:
    """A polyline of pixel points (N, 2). Dense sampling keeps it O(length), so long
    trails stay cheap; each sample is a small disc."""
    p = np.asarray(pts, dtype=np.float64)
    if closed and len(p) > 1:
        p = np.vstack((p, p[:1]))
    if len(p) < 2:
        return
    h, w = img.shape[:2]
    a, b = p[:-1], p[1:]
    pad = width + 1.0
    visible = ~((np.maximum(a[:, 0], b[:, 0]) < -pad) | (np.minimum(a[:, 0], b[:, 0]) > w + pad)
                | (np.maximum(a[:, 1], b[:, 1]) < -pad) | (np.minimum(a[:, 1], b[:, 1]) > h + pad))
    if not np.any(visible):
        return
    a, b = a[visible], b[visible]
    seg = b - a
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / 0.7).astype(int), 1)
    n = np.minimum(n, 4 * (h + w))
    idx = np.repeat(np.arange(len(seg)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    frac = (np.arange(int(n.sum())) - start) / np.repeat(n, n)
    s = a[idx] + seg[idx] * frac[:, None]
    s = np.vstack((s, b[-1:]))
    rad = max(math.ceil(0.5 * width), 0)
    ci = np.floor(s[:, 0]).astype(int)
    ri = np.floor(s[:, 1]).astype(int)
    i0, i1 = max(ci.min() - rad, 0), min(ci.max() + rad + 1, w)
    j0, j1 = max(ri.min() - rad, 0), min(ri.max() + rad + 1, h)
    if i0 >= i1 or j0 >= j1:
        return
    mask = np.zeros((j1 - j0, i1 - i0), dtype=np.float64)
    for dr in range(-rad, rad + 1):
        for dc in range(-rad, rad + 1):
            if dr * dr + dc * dc > (0.5 * width + 0.25) ** 2 and (dr, dc) != (0, 0):
                continue
            cc = ci + dc - i0
            rr = ri + dr - j0
            ok = (cc >= 0) & (cc < i1 - i0) & (rr >= 0) & (rr < j1 - j0)
            mask[rr[ok], cc[ok]] = 1.0
    _blend(img, slice(j0, j1), slice(i0, i1), mask, color, alpha)


def fill_triangle(img: Image, a: ArrayLike, b: ArrayLike, c: ArrayLike, color: RGB,
                  alpha: float = 1.0) -> None:
    P = np.array([a, b, c], dtype=np.float64)[:, :2]
    bb = _bbox(img, P[:, 0].min(), P[:, 1].min(), P[:, 0].max(), P[:, 1].max())
    if bb is None:
        return
    rows, cols, cc, rr = bb

    def edge(p: Array, q: Array) -> Array:
        return (q[0] - p[0]) * (rr - p[1]) - (q[1] - p[1]) * (cc - p[0])

    e0, e1, e2 = edge(P[0], P[1]), edge(P[1], P[2]), edge(P[2], P[0])
    inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
    _blend(img, rows, cols, inside.astype(np.float64), color, alpha)


def draw_arrow(img: Image, tail: ArrayLike, head: ArrayLike, color: RGB, width: float = 2.0,
               head_px: float = 7.0, alpha: float = 1.0) -> None:
    t = np.asarray(tail, dtype=np.float64)[:2]
    h = np.asarray(head, dtype=np.float64)[:2]
    d = h - t
    L = float(np.hypot(*d))
    if L < 1e-6:
        return
    u = d / L
    n = np.array([-u[1], u[0]])
    hl = min(head_px, 0.6 * L)
    base = h - u * hl
    draw_line(img, t, base, color, width, alpha)
    fill_triangle(img, h, base + n * 0.55 * hl, base - n * 0.55 * hl, color, alpha)


# -- a 3×5 bitmap font for labels (scale bar, axis key) ---------------------------------
_GLYPHS: dict[str, tuple[str, ...]] = {
    "0": ("###", "#.#", "#.#", "#.#", "###"), "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("###", "..#", "###", "#..", "###"), "3": ("###", "..#", ".##", "..#", "###"),
    "4": ("#.#", "#.#", "###", "..#", "..#"), "5": ("###", "#..", "###", "..#", "###"),
    "6": ("###", "#..", "###", "#.#", "###"), "7": ("###", "..#", ".#.", ".#.", ".#."),
    "8": ("###", "#.#", "###", "#.#", "###"), "9": ("###", "#.#", "###", "..#", "###"),
    ".": (".", ".", ".", ".", "#"), "-": ("...", "...", "###", "...", "..."),
    "+": ("...", ".#.", "###", ".#.", "..."), " ": ("..", "..", "..", "..", ".."),
    "m": (".....", ".....", "####.", "#.#.#", "#.#.#"),
    "x": ("#.#", "#.#", ".#.", "#.#", "#.#"), "z": ("###", "..#", ".#.", "#..", "###"),
}


def draw_text(img: Image, text: str, col: int, row: int, color: RGB = TEXT_RGB,
              scale: int = 2) -> int:
    """Draw ``text`` with its top-left corner at (col, row); return the end column."""
    h, w = img.shape[:2]
    x = col
    for ch in text:
        glyph = _GLYPHS.get(ch, _GLYPHS[" "])
        width = len(glyph[0])
        for j, line in enumerate(glyph):
            for i, bit in enumerate(line):
                if bit == "#":
                    r0, c0 = row + j * scale, x + i * scale
                    if 0 <= r0 < h and 0 <= c0 < w:
                        img[r0:min(r0 + scale, h), c0:min(c0 + scale, w)] = color
        x += (width + 1) * scale
    return x


# -- scene elements ----------------------------------------------------------------------
def nice_length(max_m: float) -> float:
    """The largest of 1, 2, 5 × 10^k not above ``max_m``."""
    k = math.floor(math.log10(max_m))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**k <= max_m:
            return m * 10.0**k
    return 10.0**k


def _fmt_m(length: float) -> str:
    return (f"{length:g}" if length >= 0.1 else f"{length:.2f}") + " m"


def heading_xz(attitude: ArrayLike) -> Array | None:
    """Body +x rotated into V and projected on the floor (unit (x, z)), or None when the
    body axis points (almost) vertically."""
    f = qrotate(attitude, BODY_FORWARD)
    v = np.array([f[0], f[2]])
    n = float(np.hypot(*v))
    return None if n < 0.15 else v / n


def render_background(window: TopViewWindow, workspace: Workspace) -> Image:
    """The static part: outside, floor, 1 m grid, obstacles and walls."""
    n = window.size_px
    img = np.empty((n, n, 3), dtype=np.uint8)
    img[:] = OUTSIDE_RGB
    room = workspace.room
    (c0, r0), (c1, r1) = window.to_pixel(room.lo), window.to_pixel(room.hi)
    fill_rect(img, c0, r0, c1, r1, FLOOR_RGB)
    # 1 m grid inside the room
    s = window.px_per_m
    step = 1.0 if s >= 12 else 2.0
    for gx in np.arange(math.ceil(room.lo[0] / step) * step, room.hi[0] + 1e-9, step):
        c = window.to_pixel([gx, 0.0, 0.0])[0]
        fill_rect(img, c - 0.5, r0, c + 0.5, r1, GRID_RGB)
    for gz in np.arange(math.ceil(room.lo[2] / step) * step, room.hi[2] + 1e-9, step):
        r = window.to_pixel([0.0, 0.0, gz])[1]
        fill_rect(img, c0, r - 0.5, c1, r + 0.5, GRID_RGB)
    for ob in workspace.obstacles:
        (oc0, or0), (oc1, or1) = window.to_pixel(ob.lo), window.to_pixel(ob.hi)
        fill_rect(img, oc0, or0, oc1, or1, OBSTACLE_RGB, 0.85)
        draw_rect_outline(img, oc0, or0, oc1, or1, (110, 75, 50), 1.0)
    draw_rect_outline(img, c0, r0, c1, r1, WALL_RGB, 1.5)
    return img


def draw_map_layer(img: Image, window: TopViewWindow, raster: NDArray[np.uint8],
                   lo_r: tuple[float, float, float], resolution_m: float) -> None:
    """The occupancy map's floor plan (``raster`` (nx, ny) over R x, y: 0 unknown, 1 free,
    2 occupied; :func:`master.ui.map_view.top_raster`) over the floor: unknown hatched
    grey, free left as the floor, occupied dark. In V a top view's columns are x_v = y_r
    and its rows z_v = x_r (q_r←v, (3.11))."""
    n = window.size_px
    s = window.px_per_m
    px = (np.arange(n) + 0.5 - 0.5 * n) / s
    j = np.floor((px + window.center_xz[0] - lo_r[1]) / resolution_m).astype(int)  # y_r
    i = np.floor((px + window.center_xz[1] - lo_r[0]) / resolution_m).astype(int)  # x_r
    ok_i = (i >= 0) & (i < raster.shape[0])
    ok_j = (j >= 0) & (j < raster.shape[1])
    if not ok_i.any() or not ok_j.any():
        return
    rows, cols = np.flatnonzero(ok_i), np.flatnonzero(ok_j)
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    cells = raster[i[r0:r1, None], j[None, c0:c1]]
    region = img[r0:r1, c0:c1].astype(np.float32)
    rr, cc = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
    hatch = ((rr + cc) % MAP_HATCH_PX) < 2
    unknown = cells == 0
    alpha = np.where(unknown, np.where(hatch, 0.75, 0.45), 0.0)
    alpha = np.where(cells == 2, 0.9, alpha).astype(np.float32)[..., None]
    color = np.where((cells == 2)[..., None], np.asarray(MAP_OCCUPIED_RGB, np.float32),
                     np.asarray(MAP_UNKNOWN_RGB, np.float32))
    region += (color - region) * alpha
    img[r0:r1, c0:c1] = (region + 0.5).astype(np.uint8)


def draw_vehicle(img: Image, window: TopViewWindow, position: ArrayLike,
                 attitude: ArrayLike | None, color: RGB, radius_m: float, alpha: float = 1.0,
                 outline: bool = True) -> None:
    """A disc of ``radius_m`` (at least 4 px) at the vehicle and a heading arrow."""
    c = window.to_pixel(position)
    rad = max(radius_m * window.px_per_m, 4.0)
    draw_disc(img, c, rad, color, alpha)
    if outline:
        draw_ring(img, c, rad, shade(color, 0.6), 1.2)
    if attitude is not None:
        h = heading_xz(attitude)
        if h is not None:
            length = max(2.4 * rad, 14.0)
            draw_arrow(img, c, c + h * length, shade(color, 0.7), 2.0,
                       head_px=max(6.0, 0.35 * length))


def draw_overlay_key(img: Image, window: TopViewWindow) -> None:
    """Scale bar (bottom left) and axis key (top left: +x right, +z down)."""
    n = window.size_px
    length = nice_length(0.3 * window.span_m)
    px = length * window.px_per_m
    r = n - 12
    fill_rect(img, 8, r - 14, 8 + max(px, 40) + 6, r + 5, (255, 255, 255), 0.75)
    draw_line(img, (11, r), (11 + px, r), TEXT_RGB, 2.0)
    draw_line(img, (11, r - 4), (11, r + 3), TEXT_RGB, 1.5)
    draw_line(img, (11 + px, r - 4), (11 + px, r + 3), TEXT_RGB, 1.5)
    draw_text(img, _fmt_m(length), 14, r - 13, TEXT_RGB, 2)
    # axis key
    o = np.array([14.0, 14.0])
    draw_arrow(img, o, o + np.array([22.0, 0.0]), (200, 40, 40), 2.0, 6.0)
    draw_arrow(img, o, o + np.array([0.0, 22.0]), (40, 90, 200), 2.0, 6.0)
    draw_text(img, "x", 41, 9, (200, 40, 40), 2)
    draw_text(img, "z", 11, 41, (40, 90, 200), 2)


@dataclass(frozen=True)
class TopViewScene:
    """Everything a top view shows, in V (the renderer reads only x and z)."""

    virtual_position: Array
    virtual_attitude: Array | None = None
    phantom_position: Array | None = None
    phantom_attitude: Array | None = None
    virtual_trail: Array | None = None
    phantom_trail: Array | None = None
    reference_path: Array | None = None
    target: Array | None = None
    predicted_position: Array | None = None
    map_raster: NDArray[np.uint8] | None = None
    """The occupancy map's floor plan (:func:`draw_map_layer`), with its corner in R and
    voxel side; None: no map (the room is drawn as before)."""
    map_lo_r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    map_resolution_m: float = 0.1


def render_top_view(window: TopViewWindow, workspace: Workspace, scene: TopViewScene,
                    background: Image | None = None, vehicle_radius_m: float = 0.22) -> Image:
    """Draw one top view; pass a cached :func:`render_background` for a fixed window."""
    img = (render_background(window, workspace) if background is None
           else background.copy())
    if scene.map_raster is not None:
        draw_map_layer(img, window, scene.map_raster, scene.map_lo_r, scene.map_resolution_m)
    if scene.reference_path is not None and len(scene.reference_path) > 1:
        draw_polyline(img, window.to_pixel(scene.reference_path), REFERENCE_RGB, 2.0, 0.9)
    for trail, color in ((scene.phantom_trail, PHANTOM_RGB), (scene.virtual_trail, VIRTUAL_RGB)):
        if trail is not None and len(trail) > 1:
            draw_polyline(img, window.to_pixel(trail), color, 1.5, 0.55)
    if scene.target is not None:
        c = window.to_pixel(scene.target)
        draw_ring(img, c, 8.0, TARGET_RGB, 2.0)
        d1, d2 = np.array([5.0, 5.0]), np.array([5.0, -5.0])
        draw_line(img, c - d1, c + d1, TARGET_RGB, 2.0)
        draw_line(img, c - d2, c + d2, TARGET_RGB, 2.0)
    if scene.phantom_position is not None:
        draw_vehicle(img, window, scene.phantom_position, scene.phantom_attitude, PHANTOM_RGB,
                     vehicle_radius_m * 1.25, alpha=0.6)
    if scene.predicted_position is not None:  # an outline: the forecast, not a report
        r_px = max(4.0, vehicle_radius_m * 1.25 * window.px_per_m)
        draw_ring(img, window.to_pixel(scene.predicted_position), r_px, PREDICTED_RGB, 2.0)
    draw_vehicle(img, window, scene.virtual_position, scene.virtual_attitude, VIRTUAL_RGB,
                 vehicle_radius_m)
    draw_overlay_key(img, window)
    return img

