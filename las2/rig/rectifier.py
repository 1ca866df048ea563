"""Rectify an unrectified pair with the maps of one calibration: :class:`StereoRectifier`.

The calibration (:mod:`las2.rig.calibration`) becomes rectification maps with OpenCV (``stereoRectify`` +
``initUndistortRectifyMap``), cached per calibration, then applied to each pair.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError
from las2.rig.calibration import CalibrationError, StereoCalibration, _fmt, require_cv2

_MAP_CACHE: OrderedDict[tuple, tuple[np.ndarray, ...]] = OrderedDict()
_MAP_CACHE_SIZE = 8
_ITER_CRITERIA = (3, 100, 1e-10)  # cv2.TERM_CRITERIA_COUNT | EPS, 100 iterations, 1e-10
_INTERPOLATION = {"nearest": 0, "linear": 1, "cubic": 2, "lanczos": 4}  # cv2.INTER_* values


def _undistort_points(cv2: Any, points: np.ndarray, k, d, r, p) -> np.ndarray:
    """Distorted pixel coordinates N×2 → rectified pixel coordinates N×2 (iterative, converged to 1e-10)."""
    pts = points.reshape(-1, 1, 2).astype(np.float64)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        out = cv2.undistortPointsIter(pts, k, d, r, p, _ITER_CRITERIA)
    else:  # OpenCV 5: undistortPoints takes the criteria
        out = cv2.undistortPoints(pts, k, d, R=r, P=p, criteria=_ITER_CRITERIA)
    return out.reshape(-1, 2)


class StereoRectifier:
    """Rectify an unrectified pair with the maps of one calibration.

    >>> rectifier = StereoRectifier(read_calibration("stereo.yaml"), alpha=0.0)
    >>> left_rect, right_rect = rectifier.rectify(left, right)   # H×W(×C) arrays, same dtype
    >>> rectifier.baseline, rectifier.Q                          # metres, 4×4 disparity-to-depth matrix

    Args:
        calibration: the rig.
        alpha: OpenCV's free scaling. 0 (default) zooms in so that every rectified pixel is valid (no black
            border, some field of view lost); 1 keeps every source pixel (black borders); in between blends.
            The rectified images have the calibration's image size.
        interpolation: ``cubic`` (default), ``linear``, ``lanczos`` or ``nearest`` resampling of the images.
            Bicubic keeps the rectified images sharper than bilinear: on the synthetic Motorcycle rig of the
            tests the disparity differs from the original pair's by 0.32 px EPE with bicubic, 0.43 px with
            bilinear.

    Attributes (rectified frame = the left camera rotated by ``R1``; both views share focal length and principal
    point): ``R1``, ``R2`` (3×3), ``P1``, ``P2`` (3×4), ``Q`` (4×4, ``[X Y Z W]ᵀ = Q·[u v d 1]ᵀ``, metres),
    ``roi1``, ``roi2`` (x, y, w, h of the all-valid rectangle).

    Maps are built on first use and cached per calibration, alpha and image size (also across instances).
    """

    def __init__(self, calibration: StereoCalibration, alpha: float = 0.0, interpolation: str = "cubic") -> None:
        cv2 = require_cv2()
        if interpolation not in _INTERPOLATION:
            raise InputError(f"interpolation must be one of {', '.join(_INTERPOLATION)}, got {interpolation!r}")
        self.interpolation = interpolation
        alpha = float(alpha)
        if not (0.0 <= alpha <= 1.0 or alpha == -1.0):
            raise InputError(f"alpha must be in [0, 1] (or -1 for OpenCV's default), got {alpha}")
        self.calibration = calibration
        self.alpha = alpha
        c = calibration
        flags = getattr(cv2, "CALIB_ZERO_DISPARITY", None) or cv2.STEREO_ZERO_DISPARITY
        r1, r2, p1, p2, q, roi1, roi2 = cv2.stereoRectify(
            c.K1, c.D1, c.K2, c.D2, c.image_size, c.R, c.T.reshape(3, 1), flags=flags, alpha=alpha
        )
        self.R1, self.R2, self.P1, self.P2, self.Q = (np.asarray(m, np.float64) for m in (r1, r2, p1, p2, q))
        self.roi1, self.roi2 = tuple(int(v) for v in roi1), tuple(int(v) for v in roi2)
        if abs(self.P2[1, 3]) > abs(self.P2[0, 3]):
            raise CalibrationError(
                f"{c.source}: a vertical stereo rig (T = {_fmt(c.T)} m is mostly along y); las2 matches "
                "horizontal pairs: rotate both images by 90° and swap the calibration axes"
            )
        if self.P2[0, 3] >= 0:
            raise CalibrationError(
                f"{c.source}: the right camera is to the left of the left camera (T = {_fmt(c.T)} m, T_x > 0): "
                "LEFT and RIGHT look swapped relative to the calibration"
            )
        self._key = (c.key(), alpha)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the input and rectified images, pixels."""
        return self.calibration.image_size

    @property
    def baseline(self) -> float:
        """Baseline of the rectified pair, metres (= ‖T‖)."""
        return float(-self.P2[0, 3] / self.P2[0, 0])

    @property
    def focal(self) -> float:
        """Focal length of the rectified views, pixels."""
        return float(self.P1[0, 0])

    @property
    def intrinsics(self) -> Any:
        """:class:`las2.rig.camera.StereoIntrinsics` of the rectified pair, read off ``Q`` (f, cx, cy, baseline in
        metres, doffs): :func:`las2.rig.camera.disparity_to_points` then equals ``cv2.reprojectImageTo3D(d, Q)``."""
        from las2.rig.camera import StereoIntrinsics

        q = self.Q
        f, cx, cy = float(q[2, 3]), float(-q[0, 3]), float(-q[1, 3])
        baseline = float(1.0 / q[3, 2])
        return StereoIntrinsics(f, f, cx, cy, baseline, float(q[3, 3] * baseline) + 0.0)

    def _maps(self) -> tuple[np.ndarray, ...]:
        cv2 = require_cv2()
        maps = _MAP_CACHE.get(self._key)
        if maps is None:
            c, size = self.calibration, self.calibration.image_size
            m1 = cv2.initUndistortRectifyMap(c.K1, c.D1, self.R1, self.P1, size, cv2.CV_16SC2)
            m2 = cv2.initUndistortRectifyMap(c.K2, c.D2, self.R2, self.P2, size, cv2.CV_16SC2)
            maps = (*m1, *m2)
            _MAP_CACHE[self._key] = maps
            while len(_MAP_CACHE) > _MAP_CACHE_SIZE:
                _MAP_CACHE.popitem(last=False)
        else:
            _MAP_CACHE.move_to_end(self._key)
        return maps

    def check_size(self, image: np.ndarray, which: str = "images") -> None:
        """Raise :class:`CalibrationError` unless ``image`` (H×W or H×W×C) has the calibrated size."""
        h, w = np.asarray(image).shape[:2]
        cw, ch = self.image_size
        if (w, h) != (cw, ch):
            hint = ""
            if abs(w / h - cw / ch) < 1e-3:
                hint = " (same aspect ratio: resize the images, or use StereoCalibration.scaled_to)"
            raise CalibrationError(
                f"{which} are {w}×{h} but {self.calibration.source} is for {cw}×{ch} (width×height){hint}"
            )

    def rectify(self, left: Any, right: Any) -> tuple[np.ndarray, np.ndarray]:
        """Undistort and rectify a pair.

        Args:
            left, right: H×W or H×W×C arrays (uint8, uint16 or float32; C ≤ 4) of the calibrated size, or image
                paths (read as RGB float32 0..255).
        Returns:
            The rectified left and right images, same shape and dtype (float64 becomes float32), black outside
            the source image.
        """
        cv2 = require_cv2()
        left, right = _as_image(left), _as_image(right)
        self.check_size(left, "the left images")
        self.check_size(right, "the right images")
        m1x, m1y, m2x, m2y = self._maps()
        mode = _INTERPOLATION[self.interpolation]
        out_l = cv2.remap(left, m1x, m1y, mode, borderMode=cv2.BORDER_CONSTANT)
        out_r = cv2.remap(right, m2x, m2y, mode, borderMode=cv2.BORDER_CONSTANT)
        return out_l.reshape(left.shape), out_r.reshape(right.shape)

    def valid_mask(self, view: str = "left") -> np.ndarray:
        """bool H×W: rectified pixels of ``view`` whose source lies inside that camera's image."""
        cv2 = require_cv2()
        maps = self._maps()
        mx, my = (maps[0], maps[1]) if view == "left" else (maps[2], maps[3])
        w, h = self.image_size
        ones = np.ones((h, w), np.uint8)
        return cv2.remap(ones, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0

    def _inverse_left_map(self) -> tuple[np.ndarray, np.ndarray]:
        key = (*self._key, "inverse-left")
        maps = _MAP_CACHE.get(key)
        if maps is None:
            cv2 = require_cv2()
            w, h = self.image_size
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            c = self.calibration
            q = _undistort_points(cv2, np.stack([u.ravel(), v.ravel()], 1), c.K1, c.D1, self.R1, self.P1)
            maps = (q[:, 0].reshape(h, w).astype(np.float32), q[:, 1].reshape(h, w).astype(np.float32))
            _MAP_CACHE[key] = maps
            while len(_MAP_CACHE) > _MAP_CACHE_SIZE:
                _MAP_CACHE.popitem(last=False)
        return maps  # type: ignore[return-value]

    def unrectify_disparity(self, disparity: np.ndarray, interpolation: str = "nearest") -> np.ndarray:
        """Warp a rectified-left map (disparity, confidence, ...) back onto the unrectified left image grid.

        For each pixel of the original (distorted) left image, the rectified map is sampled where that pixel
        lands after undistortion and rectification. The values are not changed: a disparity is still the
        rectified-frame disparity (depth = :attr:`focal` · :attr:`baseline` / d), not a shift between the
        unrectified images.

        Holes: original pixels that land outside the rectified image (cropped away by ``alpha < 1``) get NaN.
        ``nearest`` (default) never blends foreground and background disparities across an edge; ``linear``
        gives smoother maps but invents values on depth discontinuities.

        Args:
            disparity: float H×W in the rectified left frame.
        Returns:
            float32 H×W on the unrectified left grid, NaN where there is no rectified value.
        """
        cv2 = require_cv2()
        d = np.asarray(disparity, dtype=np.float32)
        self.check_size(d, "the disparity maps")
        modes = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}
        if interpolation not in modes:
            raise InputError(f"interpolation must be 'nearest' or 'linear', got {interpolation!r}")
        mx, my = self._inverse_left_map()
        return cv2.remap(
            d, mx, my, modes[interpolation], borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")
        ).astype(np.float32)

    def describe(self) -> str:
        """One line: rectified focal length, baseline and the all-valid region."""
        x, y, w, h = self.roi1
        return (
            f"rectified f = {self.focal:.1f} px, baseline = {self.baseline:.4f} m, alpha = {self.alpha:g}, "
            f"valid left region {w}×{h} at ({x}, {y})"
        )


def _as_image(image: Any) -> np.ndarray:
    if isinstance(image, (str, Path)):
        from las2.inference.image_input import load_image

        return load_image(image)
    a = np.asarray(image)
    if a.dtype == np.float64:
        a = a.astype(np.float32)
    elif a.dtype == np.bool_:
        a = a.astype(np.uint8)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] > 4):
        raise InputError(f"expected an H×W or H×W×C image (C ≤ 4), got shape {a.shape}")
    return np.ascontiguousarray(a)
