"""Writing prediction outputs: float PFM/NPY, KITTI 16-bit PNG, turbo colour image, confidence, binary PLY.

Every writer goes through :func:`atomic_write`: the file appears complete or not at all.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from las2.atomic import atomic_write
from las2.eval.visualize import (  # noqa: F401  (the colour rule lives there; re-exported for the writers' users)
    COLOUR_MARGIN,
    COLOUR_PERCENTILES,
    colorize,
    colour_range,
    describe_colour_ranges,
    turbo,
)

OUTPUT_KINDS = ("pfm", "png16", "npy", "color", "conf", "ply")
KITTI_SCALE = 256.0

# zlib level of the PNGs las2 writes: faster than PIL's default 6 for files a little larger (docs/deployment.md);
# PNG is lossless at every level.
PNG_COMPRESS_LEVEL = 3


def _save_png(path: Path, array: np.ndarray) -> None:
    from PIL import Image

    with atomic_write(path) as tmp:
        Image.fromarray(array).save(tmp, format="PNG", compress_level=PNG_COMPRESS_LEVEL)


def save_pfm(path: str | Path, disparity: np.ndarray) -> None:
    """Float32 disparity as PFM (little-endian, pixels)."""
    from las2.data.formats import write_pfm

    with atomic_write(path) as tmp:
        write_pfm(tmp, disparity)


def save_npy(path: str | Path, disparity: np.ndarray) -> None:
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.save(f, np.asarray(disparity, dtype=np.float32))


def kitti_png_values(disparity: np.ndarray) -> tuple[np.ndarray, int]:
    """Disparity (px) → KITTI uint16 values round(d·256) clipped to 0..65535, and the count of saturated pixels."""
    scaled = np.nan_to_num(np.asarray(disparity, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0) * KITTI_SCALE
    saturated = int((scaled > 65535).sum())
    return np.clip(np.round(scaled), 0, 65535).astype(np.uint16), saturated


def save_png16(path: str | Path, disparity: np.ndarray) -> int:
    """KITTI 16-bit PNG (value = disparity × 256; 0 means invalid). Warns and returns the saturated-pixel count."""
    values, saturated = kitti_png_values(disparity)
    if saturated:
        warnings.warn(
            f"{path}: {saturated} pixels exceed {65535 / KITTI_SCALE:.1f} px and were clipped in the 16-bit PNG",
            stacklevel=2,
        )
    _save_png(Path(path), values)
    return saturated


def save_color(path: str | Path, disparity: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> None:
    """Turbo colour PNG of an H×W disparity (px) on :func:`colour_range`'s range (``vmin`` / ``vmax`` fix it)."""
    _save_png(Path(path), colorize(disparity, vmin, vmax))


def save_confidence(path: str | Path, confidence: np.ndarray) -> None:
    """Confidence in [0, 1] as an 8-bit grayscale PNG (255 = 1.0)."""
    _save_png(Path(path), (np.clip(confidence, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))


def save_ply(path: str | Path, points: np.ndarray, colors: np.ndarray) -> None:
    """Binary little-endian PLY with float32 x, y, z (metres) and uint8 red, green, blue per vertex."""
    points = np.asarray(points, dtype="<f4").reshape(-1, 3)
    colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    vertex = np.empty(len(points), dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])
    vertex["xyz"] = points
    vertex["rgb"] = colors
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by las2\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(vertex.tobytes())


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read back a PLY written by :func:`save_ply`: (points N×3 float32, colors N×3 uint8)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii")
    count = int(next(line.split()[2] for line in header.splitlines() if line.startswith("element vertex")))
    vertex = np.frombuffer(data, dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)], count=count, offset=end)
    return vertex["xyz"].copy(), vertex["rgb"].copy()


def write_outputs(
    out_dir: Path,
    name: str,
    kinds: list[str],
    disparity,
    confidence,
    left_rgb=None,
    intrinsics=None,
    vmin: float | None = None,
    vmax: float | None = None,
    max_depth: float | None = None,
) -> list[Path]:
    """Write the requested files for one pair into ``out_dir``; returns the paths written.

    ``kinds`` among ``pfm`` (``NAME_disp.pfm``), ``png16`` (KITTI 16-bit PNG ``NAME_disp.png``), ``npy``,
    ``color`` (``NAME_color.png``, turbo on :func:`colour_range`'s range, ``vmin`` / ``vmax`` fixing its ends),
    ``conf`` (``NAME_conf.png``; skipped with a warning when ``confidence`` is None) and ``ply`` (``NAME.ply``,
    points in metres from ``intrinsics``, coloured by ``left_rgb``, nearer than ``max_depth``). ``disparity``:
    H×W float32 pixels.
    """
    written = []
    for kind in kinds:
        if kind == "pfm":
            path = out_dir / f"{name}_disp.pfm"
            save_pfm(path, disparity)
        elif kind == "png16":
            path = out_dir / f"{name}_disp.png"
            save_png16(path, disparity)
        elif kind == "npy":
            path = out_dir / f"{name}_disp.npy"
            save_npy(path, disparity)
        elif kind == "color":
            path = out_dir / f"{name}_color.png"
            save_color(path, disparity, vmin, vmax)
        elif kind == "conf":
            if confidence is None:
                warnings.warn("this model gives no confidence; skipping conf output", stacklevel=2)
                continue
            path = out_dir / f"{name}_conf.png"
            save_confidence(path, confidence)
        else:  # ply
            from las2.rig.camera import disparity_to_points

            path = out_dir / f"{name}.ply"
            points, index = disparity_to_points(disparity, intrinsics, max_depth)
            colors = np.clip(np.asarray(left_rgb), 0, 255).astype(np.uint8).reshape(-1, 3)[index]
            save_ply(path, points, colors)
        written.append(path)
    return written
