"""Running a matcher on a downscaled pair, for scenes whose disparities exceed the model's range.

The pair is resized by ``scale`` (bilinear with antialiasing), matched, and the disparity is resized back to the
input resolution (bilinear) and multiplied by ``W / W_scaled``: disparities stay in pixels of the input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from las2.errors import InputError

MIN_SCALE = 1.0 / 16.0
"""Smallest accepted scale factor: 1/16 (a 192-px model then covers disparities up to 3072 px)."""


def resolve_scale(scale: float | None, max_disp: float | None, model_max_disp: float) -> float:
    """The resize factor for ``scale`` or ``max_disp`` (px at input resolution); 1.0 when neither is given.

    ``max_disp`` gives ``min(1, model_max_disp / max_disp)``: the scene's largest disparity then fits the model's
    range. Raises :class:`InputError` for both at once, non-finite values, ``scale`` outside [1/16, 1] or a
    ``max_disp`` that would need a smaller scale than 1/16.
    """
    if scale is not None and max_disp is not None:
        raise InputError("give a scale or a maximum disparity, not both")
    if max_disp is not None:
        limit = model_max_disp / MIN_SCALE
        if not (math.isfinite(float(max_disp)) and 0 < float(max_disp) <= limit):
            raise InputError(f"max_disp must be > 0 and at most {limit:g} px, got {max_disp}")
        return min(1.0, float(model_max_disp) / float(max_disp))
    if scale is None:
        return 1.0
    if not (math.isfinite(float(scale)) and MIN_SCALE <= float(scale) <= 1.0):
        raise InputError(f"scale must be between {MIN_SCALE:g} and 1, got {scale}")
    return float(scale)


def scaled_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """(height, width) of an image resized by ``scale``; InputError when a side falls under 32 px."""
    from las2.inference.image_input import MIN_SIDE

    h, w = max(1, round(height * scale)), max(1, round(width * scale))
    if h < MIN_SIDE or w < MIN_SIDE:
        raise InputError(
            f"at scale {scale:.3g} the {height}×{width} pair becomes {h}×{w} px, under the {MIN_SIDE} px minimum; "
            "use a larger scale (or a smaller --max-disp)"
        )
    return h, w


def _resize(images: np.ndarray, size: tuple[int, int], antialias: bool) -> np.ndarray:
    """B×H×W×C (or B×H×W) float array → resized to ``size`` with bilinear interpolation."""
    import torch
    import torch.nn.functional as F

    t = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))
    t = t[..., None] if t.dim() == 3 else t
    out = F.interpolate(t.permute(0, 3, 1, 2), size=size, mode="bilinear", align_corners=False, antialias=antialias)
    out = out.permute(0, 2, 3, 1).numpy()
    return out[..., 0] if images.ndim == 3 else out


def run_scaled(
    predict_pairs: Callable[[list[tuple[np.ndarray, np.ndarray]]], list[Any]],
    pairs: list[tuple[np.ndarray, np.ndarray]],
    scale: float,
) -> list[Any]:
    """Run ``predict_pairs`` on the pairs resized by ``scale`` and bring the results back to input resolution.

    Args:
        predict_pairs: maps a list of (left, right) float32 H×W×3 RGB arrays to :class:`las2.StereoPrediction`.
        pairs: (left, right) float32 H×W×3 arrays in 0..255, all of one size.
        scale: resize factor (see :func:`resolve_scale`).
    Returns:
        One :class:`las2.StereoPrediction` per pair, disparity (px of the input) and confidence H×W.
    """
    from las2.inference.prediction import StereoPrediction

    height, width = pairs[0][0].shape[:2]
    size = scaled_size(height, width, scale)
    lefts = _resize(np.stack([p[0] for p in pairs]), size, antialias=True)
    rights = _resize(np.stack([p[1] for p in pairs]), size, antialias=True)
    small = predict_pairs([(lefts[i], rights[i]) for i in range(len(pairs))])
    factor = width / size[1]  # disparities are horizontal: the width ratio is exact after rounding
    disparity = _resize(np.stack([r.disparity for r in small]), (height, width), antialias=False) * factor
    results = []
    for i, r in enumerate(small):
        confidence = None
        if r.confidence is not None:
            confidence = np.clip(_resize(r.confidence[None], (height, width), antialias=False)[0], 0.0, 1.0)
        results.append(StereoPrediction(disparity[i].astype(np.float32), confidence))
    return results
