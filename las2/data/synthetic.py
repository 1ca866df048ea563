"""Procedural stereo scenes with exact dense disparity and occlusion masks.

A scene is a stack of textured planar surfaces seen by a rectified stereo pair: one infinite background plane
plus 8–24 bounded shapes (ellipses, rings, rectangles, thin bars, convex polygons, wobbly blobs) at random
depths and slants. For a plane in 3-D, disparity is an affine function of the left-image coordinates,
``d(x, y) = a + b·x + c·y``, so both views can be rendered analytically from the same scene:

* left view: pixel ``(x, y)`` sees, among the surfaces that contain ``(x, y)``, the one with the largest
  disparity (the nearest);
* right view: pixel ``(x_r, y)`` sees the point ``x_l = (x_r + a + c·y) / (1 − b)`` of each surface (the
  solution of ``x_r = x_l − d(x_l, y)``), again keeping the nearest;
* non-occluded mask: a left pixel is non-occluded when ``x − d`` lies inside the right image and no other
  surface is nearer at that (continuous) right-view position.

Texture and shading are functions of the surface point (parametrised by its left-view coordinates), so a point
has the same colour in both views (Lambertian, noise-free) and ``left(x, y) = right(x − d(x, y), y)`` holds up
to interpolation and 8-bit rounding. Textures come from procedural noise (fractal value noise, colour patches,
warped stripes) and from real photographs: the images bundled with scikit-image (``skimage.data``) and,
optionally, a folder of the user's own images.

Disparity range: ``0 … max_disparity`` with ``max_disparity = 192 · width / 768`` by default, i.e. 0–192 px at
384×768, scaled with the width for other sizes so that scenes look the same at any resolution.

Pixel centres are at integer coordinates; ``disparity`` is the left-view disparity in pixels; all pixels have
ground truth (``valid`` is all True).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from las2.inference.image_input import IMAGE_SUFFIXES as _IMAGE_EXT

__all__ = ["render_pair", "SyntheticStereoDataset", "default_max_disparity", "sample_seed"]

_SHAPES = ("ellipse", "ring", "rect", "bar", "polygon", "blob")


def default_max_disparity(width: int) -> float:
    """Largest disparity of a render of this width: 192 px at width 768, proportional otherwise."""
    return 192.0 * width / 768.0


def sample_seed(seed: int, index: int) -> int:
    """Seed of sample ``index`` of a dataset seeded with ``seed`` (independent, well-mixed streams)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, dtype=np.uint32)[0])


# ----------------------------------------------------------------------------------------------------------
# Textures
# ----------------------------------------------------------------------------------------------------------


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur with reflect padding. img H×W×C float32."""
    if sigma <= 0:
        return img
    r = max(1, int(math.ceil(2.5 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2).astype(np.float32)
    k /= k.sum()
    p = np.pad(img, ((r, r), (0, 0), (0, 0)), mode="reflect")
    out = sum(k[i] * p[i : i + img.shape[0]] for i in range(2 * r + 1))
    p = np.pad(out, ((0, 0), (r, r), (0, 0)), mode="reflect")
    return sum(k[i] * p[:, i : i + img.shape[1]] for i in range(2 * r + 1)).astype(np.float32)


def _upsample(grid: np.ndarray, size: int) -> np.ndarray:
    """Bilinear upsampling of a g×g×C grid to size×size×C (periodic)."""
    g = grid.shape[0]
    t = np.arange(size, dtype=np.float32) * (g / size)
    i0 = np.floor(t).astype(np.int64)
    f = (t - i0)[:, None]
    i1 = (i0 + 1) % g
    rows = grid[i0] * (1 - f)[:, :, None] + grid[i1] * f[:, :, None]
    cols = rows[:, i0] * (1 - f.T)[:, :, None] + rows[:, i1] * f.T[:, :, None]
    return cols


def _fractal_noise(rng: np.random.Generator, size: int, channels: int, octaves: int, base: int) -> np.ndarray:
    out = np.zeros((size, size, channels), dtype=np.float32)
    amp, total = 1.0, 0.0
    g = base
    persistence = rng.uniform(0.4, 0.7)
    for _ in range(octaves):
        if g > size:
            break
        out += amp * _upsample(rng.random((g, g, channels), dtype=np.float32), size)
        total += amp
        amp *= persistence
        g *= 2
    return out / total


def _normalise(t: np.ndarray) -> np.ndarray:
    lo = t.min(axis=(0, 1), keepdims=True)
    hi = t.max(axis=(0, 1), keepdims=True)
    return (t - lo) / np.maximum(hi - lo, 1e-6)


def _procedural_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """One procedural RGB texture, float32 size×size×3 in [0, 1], smooth at the texel scale."""
    kind = rng.integers(0, 3)
    if kind == 0:  # colour fractal noise
        tex = _normalise(_fractal_noise(rng, size, 3, octaves=6, base=int(rng.choice([2, 4, 8]))))
    elif kind == 1:  # patches of a few colours with noisy transitions
        n = _fractal_noise(rng, size, 1, octaves=5, base=int(rng.choice([4, 8])))[:, :, 0]
        n = _normalise(n[:, :, None])[:, :, 0]
        k = int(rng.integers(2, 5))
        cols = rng.random((k, 3), dtype=np.float32)
        level = np.clip((n * k).astype(np.int64), 0, k - 1)
        tex = cols[level]
        detail = _fractal_noise(rng, size, 3, octaves=4, base=16)
        tex = 0.8 * tex + 0.2 * detail
    else:  # warped stripes / rings
        yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
        warp = _fractal_noise(rng, size, 2, octaves=4, base=4) - 0.5
        freq = rng.uniform(4, 24)
        ang = rng.uniform(0, np.pi)
        phase = (np.cos(ang) * xx + np.sin(ang) * yy + 0.3 * warp[:, :, 0]) * freq * 2 * np.pi
        s = 0.5 + 0.5 * np.sin(phase)
        c0, c1 = rng.random(3, dtype=np.float32), rng.random(3, dtype=np.float32)
        tex = c0 * s[:, :, None] + c1 * (1 - s[:, :, None])
        tex = 0.85 * tex + 0.15 * _fractal_noise(rng, size, 3, octaves=4, base=16)
    return _blur(tex.astype(np.float32), 0.8)


def _to_float_rgb(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3]
    if img.dtype == np.uint8:
        out = img.astype(np.float32) / 255.0
    elif img.dtype == np.uint16:
        out = img.astype(np.float32) / 65535.0
    else:
        out = np.clip(img.astype(np.float32), 0, 1)
    return out


def _shrink(img: np.ndarray, max_side: int) -> np.ndarray:
    """Box-downsample by an integer factor so that the longer side is at most ``max_side``."""
    f = int(math.ceil(max(img.shape[:2]) / max_side))
    if f <= 1:
        return img
    h, w = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    return img[:h, :w].reshape(h // f, f, w // f, f, 3).mean(axis=(1, 3))


@functools.lru_cache(maxsize=4)
def _procedural_bank(bank_seed: int, count: int) -> tuple[np.ndarray, ...]:
    """Procedural textures, each float32 256×256×3 in [0, 1]."""
    rng = np.random.default_rng([bank_seed, 0x7E57])
    return tuple(_procedural_texture(rng) for _ in range(count))


@functools.lru_cache(maxsize=1)
def _skimage_photos() -> tuple[np.ndarray, ...]:
    """Real photographs shipped with scikit-image (BSD-licensed package data), float RGB, blurred slightly."""
    try:
        import skimage.data as skd
    except ImportError:  # pragma: no cover - scikit-image is a core dependency
        return ()
    names = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "brick", "grass", "gravel",
             "camera", "moon")  # fmt: skip
    out = []
    for name in names:
        try:
            img = getattr(skd, name)()
        except Exception:  # noqa: BLE001 - a missing optional image just shrinks the pool
            continue
        out.append(_blur(_shrink(_to_float_rgb(img), 512), 0.6))
    try:
        out.append(_blur(_shrink(_to_float_rgb(skd.stereo_motorcycle()[0]), 512), 0.6))
    except Exception:  # noqa: BLE001
        pass
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _folder_photos(folder: str, limit: int = 256) -> tuple[np.ndarray, ...]:
    from las2.data.formats import read_image

    files = sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() in _IMAGE_EXT)[:limit]
    out = []
    for p in files:
        try:
            out.append(_blur(_shrink(_to_float_rgb(read_image(p)), 512), 0.6))
        except Exception:  # noqa: BLE001 - unreadable user images are skipped
            continue
    return tuple(out)


def _texture_pool(textures: str, texture_dir: str | os.PathLike | None, bank_seed: int) -> list[np.ndarray]:
    if textures not in ("mixed", "procedural", "photo"):
        raise ValueError(f"textures must be 'mixed', 'procedural' or 'photo', got {textures!r}")
    pool: list[np.ndarray] = []
    if textures in ("mixed", "procedural"):
        pool.extend(_procedural_bank(bank_seed, 32))
    if textures in ("mixed", "photo"):
        photos = list(_skimage_photos())
        if texture_dir is not None:
            photos.extend(_folder_photos(str(Path(texture_dir).resolve())))
        pool.extend(photos)
    if not pool:
        raise ValueError("no textures available (no photos found and procedural textures disabled)")
    return pool


def _reflect(u: np.ndarray, n: int) -> np.ndarray:
    period = np.float32(2 * (n - 1))
    u = np.mod(u, period)
    return np.minimum(u, period - u)


def _sample_bilinear(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Sample tex (Ht×Wt×3) at continuous (u, v) with mirrored borders. Returns n×3 float32."""
    ht, wt = tex.shape[:2]
    u = _reflect(u, wt)
    v = _reflect(v, ht)
    u0 = np.minimum(u.astype(np.int32), wt - 2)  # u, v >= 0 here, so truncation is floor
    v0 = np.minimum(v.astype(np.int32), ht - 2)
    fu = (u - u0).astype(np.float32)[:, None]
    fv = (v - v0).astype(np.float32)[:, None]
    flat = tex.reshape(-1, 3)
    i = v0 * wt + u0
    take = np.take  # a row gather several times faster than flat[i], same values
    top = take(flat, i, axis=0) * (1 - fu) + take(flat, i + 1, axis=0) * fu
    bot = take(flat, i + wt, axis=0) * (1 - fu) + take(flat, i + wt + 1, axis=0) * fu
    return top * (1 - fv) + bot * fv


# ----------------------------------------------------------------------------------------------------------
# Scene
# ----------------------------------------------------------------------------------------------------------


@dataclass
class _Surface:
    """A planar surface: d = a + b·x + c·y in left-view pixel coordinates, bounded by a shape."""

    kind: str  # "background" or one of _SHAPES
    a: float
    b: float
    c: float
    cx: float = 0.0
    cy: float = 0.0
    cos: float = 1.0
    sin: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    bbox: tuple[float, float, float, float] = (-math.inf, math.inf, -math.inf, math.inf)  # x0, x1, y0, y1
    # appearance
    tex: int = 0
    tex_affine: tuple[float, float, float, float, float, float] = (1, 0, 0, 1, 0, 0)  # u = A·(x, y) + t
    gain: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    shade: tuple[float, float] = (0.0, 0.0)
    gray_tint: np.ndarray | None = None

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a + self.b * x + self.c * y

    def left_x_from_right(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Left-view x of the surface point seen at right-view (xr, y): solves xr = x − d(x, y)."""
        return (xr + self.a + self.c * y) / (1.0 - self.b)

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.kind == "background":
            return np.ones(np.broadcast(x, y).shape, dtype=bool)
        dx, dy = x - self.cx, y - self.cy
        p = self.cos * dx + self.sin * dy
        q = -self.sin * dx + self.cos * dy
        if self.kind in ("rect", "bar"):
            return (np.abs(p) <= self.rx) & (np.abs(q) <= self.ry)
        if self.kind in ("ellipse", "ring"):
            r2 = (p / self.rx) ** 2 + (q / self.ry) ** 2
            if self.kind == "ring":
                return (r2 <= 1.0) & (r2 >= self.extra["inner"] ** 2)
            return r2 <= 1.0
        if self.kind == "polygon":
            vx, vy = self.extra["vx"], self.extra["vy"]
            ok = np.ones(np.broadcast(p, q).shape, dtype=bool)
            n = len(vx)
            for i in range(n):  # convex, counter-clockwise: inside = left of every edge
                j = (i + 1) % n
                ok &= (vx[j] - vx[i]) * (q - vy[i]) - (vy[j] - vy[i]) * (p - vx[i]) >= 0
            return ok
        if self.kind == "blob":
            r = np.hypot(p / self.rx, q / self.ry)
            phi = np.arctan2(q, p)
            rad = np.ones_like(phi)
            for k, amp, ph in self.extra["harmonics"]:
                rad = rad + amp * np.cos(k * phi + ph)
            return r <= rad
        raise ValueError(self.kind)

    def right_bbox(self) -> tuple[float, float]:
        """x-range of the surface's bounding box in the right view."""
        x0, x1, y0, y1 = self.bbox
        xs = [(1 - self.b) * x - self.a - self.c * y for x in (x0, x1) for y in (y0, y1)]
        return min(xs), max(xs)


def _fit_plane(
    rng: np.random.Generator, d0: float, cx: float, cy: float, xs: np.ndarray, ys: np.ndarray, dmin: float,
    dmax: float, max_slope: float,
) -> tuple[float, float, float]:  # fmt: skip
    """Plane through (cx, cy, d0) with a random slant, kept inside [dmin, dmax] over the points (xs, ys)."""
    b, c = rng.uniform(-max_slope, max_slope, size=2)
    for _ in range(8):
        d = d0 + b * (xs - cx) + c * (ys - cy)
        lo, hi = d.min(), d.max()
        if lo >= dmin and hi <= dmax:
            break
        b, c = 0.5 * b, 0.5 * c
    else:
        b = c = 0.0
    return d0 - b * cx - c * cy, float(b), float(c)


def _build_scene(
    rng: np.random.Generator, h: int, w: int, max_disp: float, n_objects: int, pool_size: int
) -> list[_Surface]:
    surfaces: list[_Surface] = []
    scale = min(h, w)

    # Background: an infinite plane, far away (small disparity), often tilted like a floor or a wall.
    d_far = rng.uniform(0.0, 0.08) * max_disp
    span = rng.uniform(0.0, 0.35) * max_disp
    if rng.random() < 0.6:  # floor-like: nearer at the bottom
        b_bg, c_bg = rng.uniform(-0.2, 0.2) * span / w, span / h
    else:
        b_bg, c_bg = rng.uniform(-1, 1) * span / w, rng.uniform(-1, 1) * span / h
    # keep d >= 0 on the whole region seen by either view: x in [0, w + max_disp], y in [0, h]
    corners = [(x, y) for x in (0.0, w + max_disp) for y in (0.0, h - 1.0)]
    lo = min(b_bg * x + c_bg * y for x, y in corners)
    hi = max(b_bg * x + c_bg * y for x, y in corners)
    a_bg = d_far - lo
    if a_bg + hi > 0.45 * max_disp:  # too steep: flatten
        f = 0.45 * max_disp / max(a_bg + hi, 1e-6)
        b_bg, c_bg, a_bg = b_bg * f, c_bg * f, d_far * f - lo * f
    surfaces.append(_Surface("background", float(a_bg), float(b_bg), float(c_bg)))

    for _ in range(n_objects):
        kind = str(rng.choice(_SHAPES, p=[0.2, 0.1, 0.2, 0.12, 0.2, 0.18]))
        size = scale * math.exp(rng.uniform(math.log(0.04), math.log(0.4)))
        aspect = math.exp(rng.uniform(-0.7, 0.7))
        rx, ry = size * aspect, size / aspect
        extra: dict[str, Any] = {}
        if kind == "bar":
            rx, ry = size * rng.uniform(1.0, 2.5), max(1.5, size * rng.uniform(0.02, 0.08))
        elif kind == "ring":
            extra["inner"] = rng.uniform(0.35, 0.8)
        elif kind == "polygon":
            n = int(rng.integers(3, 8))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            extra["vx"], extra["vy"] = rx * np.cos(ang), ry * np.sin(ang)
        elif kind == "blob":
            ks = rng.choice(np.arange(2, 7), size=3, replace=False)
            amps = rng.uniform(0.03, 0.18, 3)
            extra["harmonics"] = [
                (int(k), float(a), float(rng.uniform(0, 2 * np.pi))) for k, a in zip(ks, amps, strict=True)
            ]
        theta = rng.uniform(0, np.pi)
        cx, cy = rng.uniform(-0.1 * w, 1.1 * w), rng.uniform(-0.1 * h, 1.1 * h)
        extent = max(rx, ry) * (1.6 if kind == "blob" else 1.0)
        bbox = (cx - extent, cx + extent, cy - extent, cy + extent)
        xs = np.array([bbox[0], bbox[1], bbox[0], bbox[1]])
        ys = np.array([bbox[2], bbox[2], bbox[3], bbox[3]])
        d0 = rng.uniform(0.02, 1.0) * max_disp
        max_slope = rng.uniform(0.0, 0.3) if rng.random() < 0.7 else 0.0
        a, b, c = _fit_plane(rng, d0, cx, cy, xs, ys, 0.01 * max_disp, max_disp, max_slope)
        surfaces.append(_Surface(kind, a, b, c, cx, cy, math.cos(theta), math.sin(theta), rx, ry, extra, bbox))

    for s in surfaces:  # appearance
        s.tex = int(rng.integers(0, pool_size))
        zoom = math.exp(rng.uniform(math.log(0.35), math.log(1.0)))  # texels per pixel (<= 1: magnified)
        t = rng.uniform(0, 2 * np.pi)
        ca, sa = math.cos(t) * zoom, math.sin(t) * zoom
        s.tex_affine = (ca, -sa, sa, ca, rng.uniform(0, 4096), rng.uniform(0, 4096))
        s.gain = rng.uniform(0.6, 1.3, 3).astype(np.float32)
        s.bias = rng.uniform(-0.1, 0.1, 3).astype(np.float32)
        g = rng.uniform(0, 0.6) / max(w, h)
        ang = rng.uniform(0, 2 * np.pi)
        s.shade = (g * math.cos(ang), g * math.sin(ang))
        s.gray_tint = rng.uniform(0.5, 1.0, 3).astype(np.float32) if rng.random() < 0.5 else None
    return surfaces


def _colour(s: _Surface, pool: list[np.ndarray], x: np.ndarray, y: np.ndarray, right_view: bool = False) -> np.ndarray:
    """Colour (n×3, 0..1 nominal) of surface points given by their left-view coordinates.

    A ``flat`` surface has one colour (textureless). A ``mirror`` surface blends in a reflection: a texture
    whose own disparity ``dv`` differs from the surface's, so the two views see it at different places on the
    surface (a view-dependent appearance, as on glass, water or polished paint).
    """
    flat = s.extra.get("flat")
    if flat is not None:
        col = np.broadcast_to(np.asarray(flat, np.float32), (x.shape[0], 3)).copy()
    else:
        a11, a12, a21, a22, tu, tv = (np.float32(t) for t in s.tex_affine)
        col = _sample_bilinear(pool[s.tex], a11 * x + a12 * y + tu, a21 * x + a22 * y + tv)
    mirror = s.extra.get("mirror")
    if mirror is not None:
        alpha, tex_id, dv, zoom, tu, tv = mirror
        xm = (x - s.disparity(x, y) + dv) if right_view else x  # the reflection's own position in the view
        ref = _sample_bilinear(pool[tex_id], np.float32(zoom) * xm + tu, np.float32(zoom) * y + tv)
        col = (1 - alpha) * col + alpha * ref
    if s.gray_tint is not None:
        col = col.mean(axis=1, keepdims=True) * s.gray_tint
    ref_x, ref_y = (s.cx, s.cy) if s.kind != "background" else (0.0, 0.0)
    shade = 1.0 + s.shade[0] * (x - ref_x) + s.shade[1] * (y - ref_y)
    shade = np.clip(shade, 0.4, 1.6).astype(np.float32)[:, None]
    return col * s.gain * shade + s.bias


def _shade_view(
    surfaces: list[_Surface],
    pool: list[np.ndarray],
    ids: np.ndarray,
    xl: np.ndarray,
    ys: np.ndarray,
    right_view: bool = False,
) -> np.ndarray:
    """Colour every pixel of a view from its surface id and left-view x of the surface point."""
    h, w = ids.shape
    out = np.empty((h * w, 3), dtype=np.float32)
    flat_ids = ids.ravel()
    order = np.argsort(flat_ids, kind="stable")
    counts = np.bincount(flat_ids, minlength=len(surfaces))
    xf = xl.astype(np.float32).ravel()
    yf = ys.astype(np.float32).ravel()
    start = 0
    for k, n in enumerate(counts):
        if n == 0:
            continue
        sel = order[start : start + n]
        start += n
        out[sel] = _colour(surfaces[k], pool, np.take(xf, sel), np.take(yf, sel), right_view)
    return out.reshape(h, w, 3)


def _zbuffer_left(surfaces: list[_Surface], h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    ids = np.zeros((h, w), dtype=np.int64)
    xg = np.arange(w, dtype=np.float32)
    yg = np.arange(h, dtype=np.float32)[:, None]
    disp = surfaces[0].disparity(xg[None, :], yg) * np.ones((h, 1), dtype=np.float32)
    for k, s in enumerate(surfaces[1:], start=1):
        x0, x1, y0, y1 = s.bbox
        c0, c1 = max(0, math.floor(x0)), min(w, math.ceil(x1) + 1)
        r0, r1 = max(0, math.floor(y0)), min(h, math.ceil(y1) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        X, Y = xg[None, c0:c1], yg[r0:r1]
        d = s.disparity(X, Y)
        upd = s.inside(X, Y) & (d > disp[r0:r1, c0:c1])
        disp[r0:r1, c0:c1][upd] = np.broadcast_to(d, upd.shape)[upd]
        ids[r0:r1, c0:c1][upd] = k
    return ids, disp


def _zbuffer_right(surfaces: list[_Surface], h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    ids = np.zeros((h, w), dtype=np.int64)
    xg = np.arange(w, dtype=np.float32)
    yg = np.arange(h, dtype=np.float32)[:, None]
    bg = surfaces[0]
    disp = bg.disparity(bg.left_x_from_right(xg[None, :], yg), yg)
    for k, s in enumerate(surfaces[1:], start=1):
        _, _, y0, y1 = s.bbox
        rx0, rx1 = s.right_bbox()
        c0, c1 = max(0, math.floor(rx0)), min(w, math.ceil(rx1) + 1)
        r0, r1 = max(0, math.floor(y0)), min(h, math.ceil(y1) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        Y = yg[r0:r1]
        XL = s.left_x_from_right(xg[None, c0:c1], Y)
        d = s.disparity(XL, Y)
        upd = s.inside(XL, Y) & (d > disp[r0:r1, c0:c1])
        disp[r0:r1, c0:c1][upd] = d[upd]
        ids[r0:r1, c0:c1][upd] = k
    return ids, disp


def _nonoccluded(surfaces: list[_Surface], ids: np.ndarray, disp: np.ndarray) -> np.ndarray:
    """Left pixels whose surface point is visible in the right view (exact, at continuous positions)."""
    h, w = ids.shape
    xr = np.arange(w, dtype=np.float32)[None, :] - disp
    occluded = (xr < 0) | (xr > w - 1)
    yg = np.arange(h, dtype=np.float32)[:, None]
    for k, s in enumerate(surfaces[1:], start=1):
        _, _, y0, y1 = s.bbox
        rx0, rx1 = s.right_bbox()
        r0, r1 = max(0, math.floor(y0)), min(h, math.ceil(y1) + 1)
        if r0 >= r1:
            continue
        band = xr[r0:r1]
        cand = (band >= rx0) & (band <= rx1) & (ids[r0:r1] != k) & ~occluded[r0:r1]
        rr, cc = np.nonzero(cand)
        if rr.size == 0:
            continue
        yy = yg[r0 + rr, 0]
        xq = band[rr, cc]
        xl = s.left_x_from_right(xq, yy)
        hit = s.inside(xl, yy) & (s.disparity(xl, yy) > disp[r0 + rr, cc])
        occluded[r0 + rr[hit], cc[hit]] = True
    return ~occluded


def _hard_cases(
    rng: np.random.Generator, surfaces: list[_Surface], h: int, w: int, max_disp: float, pool_size: int
) -> dict[str, list[int]]:
    """Add wires/poles and make some surfaces textureless or reflective (in place).

    Returns the indices of the surfaces of each case (``thin``, ``textureless``, ``reflective``)."""
    cases: dict[str, list[int]] = {}
    if rng.random() < 0.3:  # thin structures in front of the scene: 1.6–5 px wide bars, nearly fronto-parallel
        for _ in range(int(rng.integers(2, 7))):
            length = min(h, w) * rng.uniform(0.3, 1.2)
            half_width = rng.uniform(0.8, 2.5)
            theta = rng.uniform(0, np.pi)
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            bbox = (cx - length, cx + length, cy - length, cy + length)
            d0 = rng.uniform(0.3, 1.0) * max_disp
            a, b, c = _fit_plane(
                rng, d0, cx, cy, np.array(bbox[:2] * 2), np.repeat(bbox[2:], 2), 0.01 * max_disp, max_disp, 0.05
            )
            bar = _Surface("bar", a, b, c, cx, cy, math.cos(theta), math.sin(theta), length, half_width, {}, bbox)
            bar.tex = int(rng.integers(0, pool_size))
            bar.gain = rng.uniform(0.3, 1.2, 3).astype(np.float32)
            cases.setdefault("thin", []).append(len(surfaces))
            surfaces.append(bar)
    for k, s in enumerate(surfaces):
        u = rng.random()
        if u < (0.15 if s.kind == "background" else 0.12):
            s.extra["flat"] = rng.uniform(0.05, 0.95, 3).astype(np.float32)
            cases.setdefault("textureless", []).append(k)
        elif u < 0.2 and s.kind != "background":
            zoom = math.exp(rng.uniform(math.log(0.35), math.log(1.0)))
            dv = float(rng.uniform(0.0, max_disp))  # the reflected scene's disparity, unrelated to the surface
            s.extra["mirror"] = (
                np.float32(rng.uniform(0.25, 0.6)), int(rng.integers(0, pool_size)), dv, zoom,
                np.float32(rng.uniform(0, 4096)), np.float32(rng.uniform(0, 4096)),
            )  # fmt: skip
            cases.setdefault("reflective", []).append(k)
    return cases


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def render_pair(
    seed: int,
    height: int = 384,
    width: int = 768,
    *,
    max_disparity: float | None = None,
    num_objects: int | tuple[int, int] | None = None,
    textures: str = "mixed",
    texture_dir: str | os.PathLike | None = None,
    noise_sigma: float = 0.0,
    hard_cases: bool = False,
    return_right_disparity: bool = False,
) -> dict[str, Any]:
    """Render one rectified stereo pair with exact ground truth.

    Args:
        seed: the render is a pure function of ``seed`` and the other arguments.
        height, width: image size in pixels (any size >= 8).
        max_disparity: largest disparity in px; default ``192 · width / 768``.
        num_objects: number of bounded surfaces, or a (min, max) range; default 8–24, scaled with the area.
        textures: ``"mixed"`` (procedural + photos), ``"procedural"`` or ``"photo"``.
        texture_dir: optional folder of the user's own images to use as photo textures (read recursively).
        noise_sigma: std of independent Gaussian noise added to each view, in grey levels (0 = noise-free).
        hard_cases: also draw the cases plain scenes rarely show, each at random (see :func:`_hard_cases`):
            large disparities, thin structures (wires, poles), textureless surfaces, reflective surfaces and
            low light with sensor noise. The ground truth stays exact (a reflection is not ground truth: the
            surface is). Off by default, so that existing seeds render as before.
        return_right_disparity: also return the right-view disparity map as ``disparity_right``.

    Returns:
        Sample dict: ``left``, ``right`` uint8 H×W×3; ``disparity`` float32 H×W (left view, px, dense);
        ``valid`` bool H×W (all True); ``nonocc`` bool H×W; ``meta`` with ``dataset="synthetic"``, ``name``,
        ``seed``, ``max_disparity``, ``num_surfaces`` and ``hard_cases`` (the names of the cases drawn).
    """
    if height < 8 or width < 8:
        raise ValueError(f"render size must be at least 8×8, got {height}×{width}")
    max_disp = float(default_max_disparity(width) if max_disparity is None else max_disparity)
    rng = np.random.default_rng(int(seed))
    if num_objects is None:
        area = height * width / (384 * 768)
        lo, hi = max(2, round(8 * area**0.5)), max(3, round(24 * area**0.5))
    elif isinstance(num_objects, int):
        lo = hi = num_objects
    else:
        lo, hi = num_objects
    n_obj = int(rng.integers(lo, hi + 1))
    pool = _texture_pool(textures, texture_dir, bank_seed=0)
    hard_rng = np.random.default_rng([int(seed), 2])  # its own stream: plain scenes keep their seeds' renders
    cases: list[str] = []
    if hard_cases and max_disparity is None and hard_rng.random() < 0.25:
        max_disp = min(max_disp * hard_rng.uniform(1.2, 1.6), 0.6 * width, 192.0 * max(1.0, width / 768))
        cases.append("large_disparity")
    surfaces = _build_scene(rng, height, width, max_disp, n_obj, len(pool))
    marked = _hard_cases(hard_rng, surfaces, height, width, max_disp, len(pool)) if hard_cases else {}

    ids_l, disp_l = _zbuffer_left(surfaces, height, width)
    for name, indices in marked.items():  # name a case only where the left view shows it (≥ 0.5 % of pixels)
        if np.isin(ids_l, indices).mean() >= 0.005:
            cases.append(name)
    ids_r, disp_r = _zbuffer_right(surfaces, height, width)
    nonocc = _nonoccluded(surfaces, ids_l, disp_l)

    xg = np.arange(width, dtype=np.float32)[None, :]
    yg = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
    left = _shade_view(surfaces, pool, ids_l, np.broadcast_to(xg, (height, width)), yg)
    right = _shade_view(surfaces, pool, ids_r, xg + disp_r, yg, right_view=True)
    if hard_cases and hard_rng.random() < 0.1:  # low light: dark exposure, then sensor noise dominates
        gain = np.float32(hard_rng.uniform(0.12, 0.35))
        left, right = left * gain, right * gain
        noise_sigma = max(noise_sigma, float(hard_rng.uniform(1.5, 5.0)))
        cases.append("low_light")
    if noise_sigma > 0:
        nrng = np.random.default_rng([int(seed), 1])
        left = left + nrng.normal(0, noise_sigma / 255.0, left.shape).astype(np.float32)
        right = right + nrng.normal(0, noise_sigma / 255.0, right.shape).astype(np.float32)

    sample: dict[str, Any] = {
        "left": _to_uint8(left),
        "right": _to_uint8(right),
        "disparity": disp_l.astype(np.float32),
        "valid": np.ones((height, width), dtype=bool),
        "nonocc": nonocc,
        "meta": {
            "dataset": "synthetic",
            "name": f"synthetic_{int(seed) & 0xFFFFFFFF:010d}",
            "scene": "synthetic",
            "seed": int(seed),
            "max_disparity": max_disp,
            "num_surfaces": len(surfaces),
            "hard_cases": cases,
        },
    }
    if return_right_disparity:
        sample["disparity_right"] = disp_r.astype(np.float32)
    return sample


class SyntheticStereoDataset:
    """Map-style dataset of procedural pairs (usable with ``torch.utils.data.DataLoader``).

    Sample ``i`` is ``render_pair(sample_seed(seed, i), height, width, **render_kwargs)``: every sample is
    reproducible whatever the number of workers. (Training augmentation is applied on top, by
    :class:`las2.train.batches.KeyedDataset`.)

    Args:
        num_samples: dataset length.
        height, width: render size in pixels.
        seed: dataset seed.
        **render_kwargs: forwarded to :func:`render_pair` (``max_disparity``, ``textures``, ...).
    """

    name = "synthetic"

    def __init__(
        self,
        num_samples: int,
        height: int = 384,
        width: int = 768,
        seed: int = 0,
        **render_kwargs: Any,
    ) -> None:
        if num_samples < 1:
            raise ValueError("num_samples must be >= 1")
        self.num_samples = int(num_samples)
        self.height, self.width, self.seed = int(height), int(width), int(seed)
        self.render_kwargs = render_kwargs

    def __len__(self) -> int:
        return self.num_samples

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -self.num_samples <= index < self.num_samples:
            raise IndexError(index)
        index %= self.num_samples
        sample = render_pair(sample_seed(self.seed, index), self.height, self.width, **self.render_kwargs)
        sample["meta"]["index"] = index
        return sample


def synthetic_dataset(
    root: Any = None, num_samples: int = 1000, height: int = 384, width: int = 768, seed: int = 0, **render_kwargs: Any
) -> SyntheticStereoDataset:
    """The ``synthetic`` dataset record's factory (``root`` is ignored: the scenes are rendered, not read)."""
    return SyntheticStereoDataset(int(num_samples), int(height), int(width), seed=int(seed), **render_kwargs)
