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
    depth = fx · baseline / (disparity + doffs).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    doffs: float = 0.0

    def scaled(self, factor: float) -> StereoIntrinsics:
        """Intrinsics for images resized by ``factor`` (baseline unchanged)."""
        return StereoIntrinsics(
            self.fx * factor, self.fy * factor, self.cx * factor, self.cy * factor, self.baseline, self.doffs * factor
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
            return StereoIntrinsics(
                float(k[0, 0]),
                float(k[1, 1]),
                float(k[0, 2]),
                float(k[1, 2]),
                baseline_mm / 1000.0,
                float(calib.get("doffs", 0.0)),
            )
        calib = read_kitti_calib(path)
        for left_key, right_key in (("P_rect_02", "P_rect_03"), ("P2", "P3"), ("P_rect_101", "P_rect_103")):
            if left_key in calib and right_key in calib:
                p2, p3 = np.asarray(calib[left_key]), np.asarray(calib[right_key])
                fx = float(p2[0, 0])
                baseline = (float(p2[0, 3]) - float(p3[0, 3])) / fx
                doffs = float(p3[0, 2]) - float(p2[0, 2])
                return StereoIntrinsics(fx, float(p2[1, 1]), float(p2[0, 2]), float(p2[1, 2]), baseline, doffs)
    except (KeyError, IndexError, ValueError, Las2Error) as exc:
        raise InputError(f"cannot read intrinsics from {path}: {exc}") from exc
    raise InputError(f"{path} is neither a Middlebury calib.txt (cam0=..., baseline=...) nor a KITTI calibration")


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
