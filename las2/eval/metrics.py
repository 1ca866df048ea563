"""Disparity error metrics: end-point error, bad-X and KITTI D1.

All functions take a predicted and a ground-truth disparity of the same shape (any shape: H×W, 1×H×W,
B×1×H×W; numpy arrays or torch tensors) in pixels, and an optional boolean mask of the same shape that
selects the pixels to score. Without a mask, the pixels with finite, positive ground truth are scored.

- ``epe`` is the mean absolute error |d_pred − d_gt| in pixels.
- ``bad`` is the percentage (0–100) of scored pixels with |d_pred − d_gt| > threshold px.
- ``d1`` is the KITTI 2015 outlier rate in percent: |d_pred − d_gt| > 3 px **and** > 5 % of d_gt.

A prediction that is not finite (NaN, ±inf) counts as an infinitely wrong pixel: it is an outlier for
``bad``/``d1`` and makes ``epe`` infinite. With no scored pixel every metric is NaN.
Each function scores the pixels of all images passed together (pooled); :mod:`las2.eval.runner`
decides per benchmark whether to pool over pixels or to average per-image values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from las2.errors import InputError

D1_ABS_PX = 3.0
D1_REL = 0.05


def _to_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):  # torch.Tensor, without importing torch
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _scored(pred: Any, gt: Any, valid: Any | None) -> tuple[np.ndarray, np.ndarray]:
    """Return (abs_error, gt) as float64 1-D arrays over the scored pixels."""
    p = _to_numpy(pred).astype(np.float64, copy=False)
    g = _to_numpy(gt).astype(np.float64, copy=False)
    if p.shape != g.shape:
        p, g = np.squeeze(p), np.squeeze(g)
        if p.shape != g.shape:
            raise InputError(f"prediction shape {p.shape} differs from ground-truth shape {g.shape}")
    if valid is None:
        mask = np.isfinite(g) & (g > 0)
    else:
        mask = _to_numpy(valid).astype(bool, copy=False)
        if mask.shape != g.shape:
            mask = np.squeeze(mask)
            if mask.shape != g.shape:
                raise InputError(f"mask shape {mask.shape} differs from ground-truth shape {g.shape}")
        mask = mask & np.isfinite(g)
    p, g = p[mask], g[mask]
    err = np.abs(p - g)
    err[~np.isfinite(err)] = np.inf
    return err, g


def epe(pred: Any, gt: Any, valid: Any | None = None) -> float:
    """Mean absolute disparity error in pixels over the scored pixels (NaN if there are none)."""
    err, _ = _scored(pred, gt, valid)
    return float(err.mean()) if err.size else float("nan")


def bad(pred: Any, gt: Any, valid: Any | None = None, threshold: float = 1.0) -> float:
    """Percentage of scored pixels whose absolute error exceeds ``threshold`` pixels (strictly)."""
    err, _ = _scored(pred, gt, valid)
    return float(100.0 * np.mean(err > threshold)) if err.size else float("nan")


def d1(pred: Any, gt: Any, valid: Any | None = None) -> float:
    """KITTI D1 in percent: pixels with error > 3 px and error > 5 % of the ground-truth disparity."""
    err, g = _scored(pred, gt, valid)
    if not err.size:
        return float("nan")
    return float(100.0 * np.mean(d1_outliers(err, g)))


def d1_outliers(abs_err: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Boolean outlier flags of the KITTI rule for absolute errors ``abs_err`` at disparities ``gt`` (px)."""
    return (abs_err > D1_ABS_PX) & (abs_err > D1_REL * np.abs(gt))


@dataclass(frozen=True)
class ImageStats:
    """Sufficient statistics of one image, so that metrics can be pooled over pixels or averaged per image.

    ``n`` scored pixels; ``abs_err_sum`` the sum of absolute errors (px); ``bad_counts`` the number of pixels
    above each bad-X threshold (keyed by threshold in px); ``d1_count`` the KITTI outliers.
    """

    n: int
    abs_err_sum: float
    bad_counts: dict[float, int]
    d1_count: int

    @property
    def epe(self) -> float:
        return self.abs_err_sum / self.n if self.n else float("nan")

    def bad(self, threshold: float) -> float:
        return 100.0 * self.bad_counts[threshold] / self.n if self.n else float("nan")

    @property
    def d1(self) -> float:
        return 100.0 * self.d1_count / self.n if self.n else float("nan")


def image_stats(
    pred: Any, gt: Any, valid: Any | None = None, thresholds: tuple[float, ...] = (1.0, 2.0, 3.0)
) -> ImageStats:
    """Compute :class:`ImageStats` for one image (or any set of pixels scored together)."""
    err, g = _scored(pred, gt, valid)
    return ImageStats(
        n=int(err.size),
        abs_err_sum=float(err.sum()),
        bad_counts={float(t): int(np.count_nonzero(err > t)) for t in thresholds},
        d1_count=int(np.count_nonzero(d1_outliers(err, g))),
    )


BAND_RADIUS_PX = 3
"""Half-width of the boundary band: pixels within this many px (Chebyshev distance) of a depth discontinuity."""
DISCONTINUITY_JUMP_PX = 2.0
"""Two 4-neighbours with valid ground truth whose disparities differ by more than this (px) mark a discontinuity."""
BAND_THRESHOLD_PX = 2.0
"""The bad-X threshold (px) that ``las2 eval`` reports in the boundary band, beside the band's EPE."""


def discontinuity_band(
    gt: Any, valid: Any | None = None, radius: int = BAND_RADIUS_PX, jump: float = DISCONTINUITY_JUMP_PX
) -> np.ndarray:
    """The boundary band of a ground-truth disparity: bool H×W, True within ``radius`` px of a discontinuity.

    ``gt``: H×W px (inf/NaN/≤0 = unknown); ``valid``: optional bool H×W of usable ground truth. A discontinuity
    lies between two horizontally or vertically adjacent pixels that both have valid ground truth differing by
    more than ``jump`` px; both pixels are marked, and the mark is dilated by a (2·radius+1)² square. Where the
    ground truth is sparse (KITTI's LiDAR) only the jumps between measured neighbours count.
    """
    g = _to_numpy(gt).astype(np.float64)
    g = g.reshape(g.shape[-2:])
    known = np.isfinite(g) & (g > 0)
    if valid is not None:
        known &= _to_numpy(valid).astype(bool).reshape(g.shape)
    g = np.where(known, g, 0.0)
    edge = np.zeros(g.shape, dtype=bool)
    jx = known[:, 1:] & known[:, :-1] & (np.abs(g[:, 1:] - g[:, :-1]) > jump)
    jy = known[1:, :] & known[:-1, :] & (np.abs(g[1:, :] - g[:-1, :]) > jump)
    edge[:, 1:] |= jx
    edge[:, :-1] |= jx
    edge[1:, :] |= jy
    edge[:-1, :] |= jy
    if radius <= 0 or not edge.any():
        return edge
    h, w = edge.shape
    padded = np.pad(edge, radius)
    rows = np.zeros((h + 2 * radius, w), dtype=bool)
    for dx in range(2 * radius + 1):
        rows |= padded[:, dx : dx + w]
    band = np.zeros((h, w), dtype=bool)
    for dy in range(2 * radius + 1):
        band |= rows[dy : dy + h]
    return band
