"""Synthetic unrectified pairs: a rectified pair warped into the images of a distorted, rotated rig.

Used to test rectification on real pixels. Given a rig calibration (K1 D1 K2 D2 R T) and the ``alpha`` that
rectification will use, OpenCV's ``stereoRectify`` fixes the rectified frame (R1, R2, P1, P2). The rectified pair
is declared to be the images in that frame; each camera's raw image then follows by inverting the rectification:
for a raw pixel p, q = undistort-and-rectify(p) (``cv2.undistortPoints`` with R_i, P_i) and raw(p) = rectified(q).
Rectifying the raw pair with the same calibration and alpha gives back the rectified pair (up to interpolation),
so disparities computed on it can be compared pixel by pixel with disparities on the original pair.

Only OpenCV is used here (not :class:`las2.rig.StereoRectifier`), so tests built on it check the las2 readers and
rectifier independently.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from las2.rig.calibration import StereoCalibration, require_cv2, rodrigues
from las2.rig.rectifier import _undistort_points


def make_rig(
    width: int,
    height: int,
    focal: float,
    baseline: float,
    rotation: Sequence[float] = (0.008, -0.012, 0.015),
    focal_ratio: float = 1.02,
    distortion_left: Sequence[float] = (-0.08, 0.03, 0.0, 0.0, 0.0),
    distortion_right: Sequence[float] = (-0.05, 0.01, 0.0, 0.0, 0.0),
    principal_offset: tuple[float, float] = (4.0, -3.0),
    centre_offset: tuple[float, float] = (0.002, 0.001),
) -> StereoCalibration:
    """A horizontal rig with known imperfections.

    Args:
        width, height: image size (px).
        focal: left focal length (px); the right camera has ``focal · focal_ratio``.
        baseline: distance between the camera centres along the left camera's x axis (metres).
        rotation: rotation vector (rad) of the right camera relative to the left one (R of X_r = R·X_l + T).
        distortion_left, distortion_right: OpenCV distortion coefficients (k1 k2 p1 p2 k3).
        principal_offset: right principal point minus the image centre (px); the left one is at the centre.
        centre_offset: (y, z) offset of the right camera centre from the left camera's x axis (metres).
    """
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    k1 = np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])
    f2 = focal * focal_ratio
    k2 = np.array([[f2, 0.0, cx + principal_offset[0]], [0.0, f2, cy + principal_offset[1]], [0.0, 0.0, 1.0]])
    r = rodrigues(rotation)
    centre_right = np.array([baseline, centre_offset[0], centre_offset[1]])  # in the left camera frame
    t = -r @ centre_right
    return StereoCalibration(
        k1, np.asarray(distortion_left), k2, np.asarray(distortion_right), r, t, (width, height), "synthetic rig"
    )


def unrectify_pair(
    left: np.ndarray, right: np.ndarray, calibration: StereoCalibration, alpha: float = 0.0
) -> dict[str, Any]:
    """Raw (distorted, unrectified) images of ``calibration`` whose rectification at ``alpha`` is (left, right).

    Args:
        left, right: the rectified pair, uint8 H×W×3, of the calibration's image size.
    Returns:
        dict with ``left``, ``right`` (uint8 H×W×3 raw images, black where the raw pixel sees outside the
        rectified images), ``valid_left``, ``valid_right`` (bool H×W, raw pixels that see inside), and the
        rectification ``R1 R2 P1 P2 Q`` used.
    """
    cv2 = require_cv2()
    c = calibration
    w, h = c.image_size
    if left.shape[:2] != (h, w) or right.shape[:2] != (h, w):
        raise ValueError(f"images must be {w}×{h} (the calibration's size), got {left.shape} and {right.shape}")
    flags = getattr(cv2, "CALIB_ZERO_DISPARITY", None) or cv2.STEREO_ZERO_DISPARITY
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        c.K1, c.D1, c.K2, c.D2, c.image_size, c.R, c.T.reshape(3, 1), flags=flags, alpha=alpha
    )
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    grid = np.stack([u.ravel(), v.ravel()], 1)
    out: dict[str, Any] = {"R1": r1, "R2": r2, "P1": p1, "P2": p2, "Q": q}
    for name, image, k, d, rr, pp in (("left", left, c.K1, c.D1, r1, p1), ("right", right, c.K2, c.D2, r2, p2)):
        rect = _undistort_points(cv2, grid, k, d, rr, pp)
        mx = rect[:, 0].reshape(h, w).astype(np.float32)
        my = rect[:, 1].reshape(h, w).astype(np.float32)
        out[name] = cv2.remap(np.ascontiguousarray(image), mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT)
        out[f"valid_{name}"] = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    return out
