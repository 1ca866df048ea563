"""LAS2-H's combined geometry encoding volume: two 2-level pyramids and their 1-D linear lookup.

- Geometry pyramid: the raw group-wise volume Gv (B×G×D×h×w) seen per pixel as a G×D array, and its average over
  disparity pairs (G×D/2).
- All-pairs pyramid: A0[b, y, x, v] = mean_c left[b, c, y, x] · right[b, c, y, v] for every column v (including
  v > x), and its average over column pairs.

The lookup interpolates both pyramids at 9 taps around the current disparity with ``F.grid_sample`` (bilinear,
``align_corners=True``, zero padding) on N×C×1×n tensors, N = B·h·w pixels in (b, y, x) order. It exports to ONNX
(GridSample, opset ≥ 16) and uses no gather or ``AdaptiveMaxPool2d``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def all_pairs_correlation(left: Tensor, right: Tensor) -> Tensor:
    """Correlation of every left pixel with every right pixel of the same row (channel mean).

    A[b, y, x, v] = (1/C) Σ_c left[b, c, y, x] · right[b, c, y, v].

    Args:
        left, right: B×C×h×w features (1/4 resolution).
    Returns:
        B×h×w×w volume (last axis: right column v).
    """
    channels = left.shape[1]
    return torch.matmul(left.permute(0, 2, 3, 1), right.permute(0, 2, 1, 3)) / channels


def pool_pairs(volume: Tensor) -> Tensor:
    """Average adjacent pairs along the last axis: …×n → …×⌊n/2⌋ (avg_pool2d kernel and stride [1, 2]).

    Written as a reshape and a mean over the pairs (one ReduceMean in ONNX, not two strided Slices).
    """
    n = volume.shape[-1] // 2
    return volume[..., : 2 * n].reshape(*volume.shape[:-1], n, 2).mean(dim=-1)


def _sample(volume: Tensor, positions: Tensor) -> Tensor:
    """1-D linear interpolation of each pixel's array at given positions, zero outside [0, n − 1].

    Args:
        volume: N×C×1×n, one C×n array per pixel, n ≥ 2 (always true for H: n ≥ w/2 ≥ 4 for inputs ≥ 32 px).
        positions: N×1×T×1 sampling positions u in the array's own index units (0 … n − 1).
    Returns:
        N×C×1×T samples. The position is normalized as 2u/(n − 1) − 1 for ``align_corners=True`` (y = 0), the
        same expression the official code evaluates, so the result is bit-identical to it.
    """
    n = volume.shape[-1]
    gx = 2 * positions / (n - 1) - 1
    grid = torch.cat([gx, torch.zeros_like(gx)], dim=-1)
    return F.grid_sample(volume, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


class GeometryEncodingVolume:
    """The two pyramids of one forward pass, built once and sampled at every iteration.

    Args:
        group_volume: B×G×D×h×w raw group-wise correlation (G = 8, D = 48).
        left, right: B×C×h×w matching features p2 (C = 40).
        num_levels: pyramid levels (2).
        radius: taps t = −radius … radius (4 → 9 taps).
    """

    def __init__(self, group_volume: Tensor, left: Tensor, right: Tensor, num_levels: int = 2, radius: int = 4) -> None:
        b, g, d, h, w = group_volume.shape
        self.num_levels = num_levels
        self.radius = radius
        self.shape = (b, h, w)
        geometry = group_volume.permute(0, 3, 4, 1, 2).reshape(b * h * w, g, 1, d)
        pairs = all_pairs_correlation(left, right).reshape(b * h * w, 1, 1, w)
        self.geometry = [geometry]
        self.pairs = [pairs]
        for _ in range(1, num_levels):
            self.geometry.append(pool_pairs(self.geometry[-1]))
            self.pairs.append(pool_pairs(self.pairs[-1]))

    @property
    def channels(self) -> int:
        """Channels of :meth:`lookup`'s output: levels × taps × (groups + 1) = 2 × 9 × 9 = 162."""
        groups = self.geometry[0].shape[1]
        return self.num_levels * (2 * self.radius + 1) * (groups + 1)

    def lookup(self, disparity: Tensor, columns: Tensor, taps: Tensor) -> Tensor:
        """Sample both pyramids around the current disparity.

        For level l (s = 2^l) and tap t: geo_l[g, t] = interp(V_l[g], δ/s + t) and
        corr_l[t] = interp(A_l, x/s − δ/s + t); taps are not scaled.

        Args:
            disparity: B×1×h×w current disparity δ in quarter-resolution pixels.
            columns: B×1×h×w column index x of each pixel (float).
            taps: 1×1×T×1 offsets −radius … radius (the model's ``dx`` buffer).
        Returns:
            B×(levels·T·(G+1))×h×w, contiguous, channels [geo_0 (g·T + t), corr_0 (t), geo_1, corr_1].
        """
        b, h, w = self.shape
        delta = disparity.reshape(b * h * w, 1, 1, 1)
        x = columns.reshape(b * h * w, 1, 1, 1)
        blocks = []
        for level in range(self.num_levels):
            scale = 2**level
            geo = _sample(self.geometry[level], taps + delta / scale)
            corr = _sample(self.pairs[level], x / scale - delta / scale + taps)
            blocks.append(geo.reshape(b, h, w, -1))
            blocks.append(corr.reshape(b, h, w, -1))
        return torch.cat(blocks, dim=-1).permute(0, 3, 1, 2).contiguous().float()


def column_index(disparity: Tensor) -> Tensor:
    """Column index x = 0 … w−1 of every pixel, B×1×h×w float, for a B×1×h×w disparity map."""
    b, _, h, w = disparity.shape
    x = torch.arange(w, device=disparity.device, dtype=disparity.dtype)
    return x.view(1, 1, 1, w).expand(b, 1, h, w)
