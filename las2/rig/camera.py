"""Pinhole stereo intrinsics and disparity → depth / point-cloud conversion."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from las2.errors import InputError


@dataclass(frozen=True)
class StereoIntrinsics:
    """Rectified stereo camera: focal lengths and principal point in pixels, baseline in metres.

    ``doffs`` is the x-difference of the principal points (cx_right − cx_left, Middlebury's ``doffs``) in pixels;
    depth = fx · baseline / (disparity + doffs). ``image_size`` is the (height, width) in pixels the calibration
    was made for, when the calibration file says (Middlebury/ETH3D ``width``/``height``, KITTI ``S_rect_02``).
    Focal lengths and baseline must be positive and every value finite (:class:`InputError` otherwise).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    doffs: float = 0.0
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        import math

        for name in ("fx", "fy", "cx", "cy", "baseline", "doffs"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"camera {name} must be finite, got {getattr(self, name)}")
        for name, unit in (("fx", "px"), ("fy", "px"), ("baseline", "m")):
            if getattr(self, name) <= 0:
                raise InputError(f"camera {name} must be > 0 {unit}, got {getattr(self, name):g}")

    def check_image_size(self, height: int, width: int, source: str = "the calibration") -> None:
        """Raise :class:`InputError` when the calibration was made for another image size than height×width."""
        if self.image_size is not None and tuple(self.image_size) != (height, width):
            h, w = self.image_size
            raise InputError(
                f"{source} is for {w}×{h} images but the image is {width}×{height} (width×height); "
                "use the calibration of this resolution"
            )

    def scaled(self, factor: float) -> StereoIntrinsics:
        """Intrinsics for images resized by ``factor`` (baseline unchanged)."""
        size = None
        if self.image_size is not None:
            size = (round(self.image_size[0] * factor), round(self.image_size[1] * factor))
        return StereoIntrinsics(
            self.fx * factor,
            self.fy * factor,
            self.cx * factor,
            self.cy * factor,
            self.baseline,
            self.doffs * factor,
            size,
        )


def read_intrinsics(path: str | Path) -> StereoIntrinsics:
    """Read a Middlebury/ETH3D ``calib.txt`` (baseline in mm) or a KITTI calibration file (P2/P3 or
    P_rect_02/P_rect_03, metres).
    """
    from las2.data.formats import read_calib, read_kitti_calib
    from las2.errors import Las2Error

    path = Path(path)
    if not path.is_file():
        raise InputError(f"calibration file not found: {path}")
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        if "cam0" in text and "=" in text:
            calib = read_calib(path)
            k = calib["cam0"]
            baseline_mm = float(calib.get("baseline", 0.0))
            size = (int(calib["height"]), int(calib["width"])) if "width" in calib and "height" in calib else None
            return StereoIntrinsics(
                float(k[0, 0]),
                float(k[1, 1]),
                float(k[0, 2]),
                float(k[1, 2]),
                baseline_mm / 1000.0,
                float(calib.get("doffs", 0.0)),
                size,
            )
        calib = read_kitti_calib(path)
        for left_key, right_key in (("P_rect_02", "P_rect_03"), ("P2", "P3"), ("P_rect_101", "P_rect_103")):
            if left_key in calib and right_key in calib:
                p2, p3 = np.asarray(calib[left_key]), np.asarray(calib[right_key])
                fx = float(p2[0, 0])
                baseline = (float(p2[0, 3]) - float(p3[0, 3])) / fx
                doffs = float(p3[0, 2]) - float(p2[0, 2])
                size = _kitti_size(calib, left_key)
                return StereoIntrinsics(fx, float(p2[1, 1]), float(p2[0, 2]), float(p2[1, 2]), baseline, doffs, size)
    except (KeyError, IndexError, ValueError, Las2Error) as exc:
        raise InputError(f"cannot read intrinsics from {path}: {exc}") from exc
    raise InputError(f"{path} is neither a Middlebury calib.txt (cam0=..., baseline=...) nor a KITTI calibration")


def _kitti_size(calib: dict, projection_key: str) -> tuple[int, int] | None:
    """(height, width) from KITTI's ``S_rect_0N`` (width height) matching ``P_rect_0N``, if present."""
    key = projection_key.replace("P_rect_", "S_rect_")
    value = calib.get(key)
    if key == projection_key or value is None or np.size(value) != 2:
        return None
    width, height = (int(round(float(v))) for v in np.ravel(value))
    return height, width


def disparity_to_points(
    disparity: np.ndarray,
    intrinsics: StereoIntrinsics,
    max_depth: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a left-view disparity map to 3-D points in the left camera frame (metres).

    Z = fx·B/(d + doffs), X = (u − cx)·Z/fx, Y = (v − cy)·Z/fy; pixels with d + doffs ≤ 0, non-finite values or
    Z > max_depth are dropped.

    Returns:
        (points float32 N×3, flat pixel indices int64 N into the H×W map).
    """
    d = np.asarray(disparity, dtype=np.float64)
    h, w = d.shape
    denom = d + intrinsics.doffs
    ok = np.isfinite(denom) & (denom > 1e-6)
    z = np.where(ok, intrinsics.fx * intrinsics.baseline / np.where(ok, denom, 1.0), 0.0)
    if max_depth is not None:
        ok &= z <= max_depth
    v, u = np.nonzero(ok)
    z = z[v, u]
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1).astype(np.float32), (v * w + u).astype(np.int64)
