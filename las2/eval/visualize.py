"""Colour-coded disparity and error images (uint8 H×W×3 RGB), without matplotlib."""

from __future__ import annotations

import numpy as np

# Disparity: viridis-like ramp from near (bright) to far (dark) is the usual reading; we map low→dark.
_DISP_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_DISP_COLORS = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], float)

# Error: blue (well below the threshold) → yellow (at it) → dark red (4× the threshold and more).
_ERR_STOPS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0])
_ERR_COLORS = np.array(
    [(49, 54, 149), (69, 117, 180), (171, 217, 233), (254, 224, 144), (244, 109, 67), (165, 0, 38)], float
)


def _ramp(values: np.ndarray, stops: np.ndarray, colors: np.ndarray) -> np.ndarray:
    out = np.empty(values.shape + (3,), dtype=np.float64)
    for c in range(3):
        out[..., c] = np.interp(values, stops, colors[:, c])
    return out


def colorize_disparity(disp: np.ndarray, vmin: float = 0.0, vmax: float | None = None) -> np.ndarray:
    """Map an H×W disparity (px) to RGB; values are scaled to [vmin, vmax] (vmax: 99th percentile if None).

    Non-finite pixels are black.
    """
    d = np.asarray(disp, dtype=np.float64)
    finite = np.isfinite(d)
    if vmax is None:
        vmax = float(np.percentile(d[finite], 99)) if finite.any() else 1.0
    scale = max(vmax - vmin, 1e-6)
    t = np.clip((np.where(finite, d, vmin) - vmin) / scale, 0.0, 1.0)
    rgb = _ramp(t, _DISP_STOPS, _DISP_COLORS)
    rgb[~finite] = 0
    return rgb.round().astype(np.uint8)


def colorize_error(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, threshold: float = 3.0) -> np.ndarray:
    """Map |pred − gt| on the scored pixels (``mask``) to RGB relative to ``threshold`` px; others are black."""
    err = np.abs(np.asarray(pred, np.float64) - np.asarray(gt, np.float64))
    m = np.asarray(mask, bool) & np.isfinite(err)
    ratio = np.where(m, err / max(threshold, 1e-6), 0.0)
    rgb = _ramp(np.clip(ratio, 0.0, _ERR_STOPS[-1]), _ERR_STOPS, _ERR_COLORS)
    rgb[~m] = 0
    return rgb.round().astype(np.uint8)
