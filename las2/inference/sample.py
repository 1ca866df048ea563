"""A real stereo pair at any size, for export checks and benchmarks (works offline).

The default pair is scikit-image's embedded ``skimage.data.stereo_motorcycle()`` (Middlebury 2014
"Motorcycle", down-sampled to 500×741). It is resized with its aspect ratio kept so that it covers the
requested size, then center-cropped: the content stays a rectified pair (both views get the same transform),
only its disparity range scales with the resize factor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError


def fit_to_size(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize H×W×3 (float or uint8) to cover height×width with the aspect ratio kept, then center-crop.

    Returns float32 height×width×3 in the input's value range (bilinear resampling).
    """
    from PIL import Image

    h, w = image.shape[:2]
    scale = max(height / h, width / w)
    new_h, new_w = max(height, round(h * scale)), max(width, round(w * scale))
    channels = [
        np.asarray(
            Image.fromarray(np.ascontiguousarray(image[..., c], dtype=np.float32)).resize(
                (new_w, new_h), Image.BILINEAR
            )
        )
        for c in range(image.shape[2])
    ]
    resized = np.stack(channels, axis=-1)
    top, left = (new_h - height) // 2, (new_w - width) // 2
    return np.ascontiguousarray(resized[top : top + height, left : left + width], dtype=np.float32)


def default_pair() -> tuple[np.ndarray, np.ndarray]:
    """The embedded Middlebury "Motorcycle" pair as RGB float32 500×741×3 in 0..255."""
    from skimage.data import stereo_motorcycle

    left, right, _ = stereo_motorcycle()
    return left.astype(np.float32), right.astype(np.float32)


def sample_pair(
    height: int, width: int, left: str | Path | Any | None = None, right: str | Path | Any | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A rectified pair as two float32 1×3×height×width arrays (RGB, 0..255).

    Args:
        height, width: output size in pixels.
        left, right: optional user images (paths, PIL, numpy or tensors, see :func:`las2.inference.image_input.to_rgb`);
            both or neither. Default: the embedded Motorcycle pair.
    """
    from las2.inference.image_input import check_pair, to_rgb

    if (left is None) != (right is None):
        raise InputError("give both --left and --right, or neither (the embedded Motorcycle pair is used)")
    if left is None:
        left_rgb, right_rgb = default_pair()
    else:
        left_rgb, right_rgb = to_rgb(left), to_rgb(right)
        check_pair(left_rgb, right_rgb)
    out = [fit_to_size(im, height, width).transpose(2, 0, 1)[None].copy() for im in (left_rgb, right_rgb)]
    return out[0], out[1]
