"""LAS2-H's combined geometry encoding volume: two 2-level pyramids and their 1-D linear lookup.

- Geometry pyramid: the raw group-wise volume Gv (B×G×D×h×w) seen per pixel as a G×D array, and its average over
  disparity pairs (G×D/2).
- All-pairs pyramid: A0[b, y, x, v] = mean_c left[b, c, y, x] · right[b, c, y, v] for every column v (including
  v > x), and its average over column pairs.

The lookup interpolates both pyramids at 9 taps around the current disparity with ``F.grid_sample`` (bilinear,
``align_corners=True``, zero padding) on N×C×1×n tensors, N = B·h·w pixels in (b, y, x) order. It exports to ONNX
(GridSample, opset ≥ 16) and uses no gather or ``AdaptiveMaxPool2d``.

LAS2-H's forward reaches these through an encoding component (``LAS2H.encoding``): :class:`GridSampleEncoding`
(the reference above), :class:`GatherEncoding` (export: :func:`gather_linear`, GatherElements instead of
GridSample) and :class:`PixelRowEncoding` (CPU inference: per-pixel volume layout, lookup as pixel rows). All three
give the same values to float rounding.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from las2.models.cost_volume import groupwise_correlation, groupwise_volume_pixels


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


def gather_linear(volume: Tensor, positions: Tensor) -> Tensor:
    """1-D linear interpolation of each pixel's arrays at given positions, zero outside [0, n − 1].

    The values of :func:`_sample` (bilinear ``grid_sample``, ``align_corners=True``, zero padding, on N×C×1×n) to
    float rounding, from one gather of both neighbours instead of a GridSample (ONNX: GatherElements, which
    onnxruntime runs faster than GridSample).

    Args:
        volume: N×C×n, one C×n array per pixel.
        positions: N×1×T positions u in index units (0 … n − 1), shared by the C arrays.
    Returns:
        N×C×T samples.
    """
    n_pix, channels, n = volume.shape
    taps = positions.shape[-1]
    lower = torch.floor(positions)
    frac = positions - lower
    index0 = lower.clamp(0, n - 1)
    index1 = (lower + 1).clamp(0, n - 1)
    # weight of a neighbour outside the array is 0 (zero padding)
    w0 = (1.0 - frac) * ((lower >= 0) & (lower <= n - 1)).to(volume.dtype)
    w1 = frac * ((lower >= -1) & (lower <= n - 2)).to(volume.dtype)
    index = torch.cat([index0, index1], dim=-1).to(torch.int64).expand(n_pix, channels, 2 * taps)
    both = torch.gather(volume, 2, index)
    return both[..., :taps] * w0 + both[..., taps:] * w1


class GatherEncodingVolume(GeometryEncodingVolume):
    """:class:`GeometryEncodingVolume` whose lookup reads with :func:`gather_linear` (no GridSample; for export).

    Same arguments and :meth:`lookup` contract; the pyramids are kept as N×C×n arrays. Same values to float
    rounding.
    """

    def __init__(self, group_volume: Tensor, left: Tensor, right: Tensor, num_levels: int = 2, radius: int = 4) -> None:
        super().__init__(group_volume, left, right, num_levels, radius)
        self.geometry = [v.flatten(1, 2) for v in self.geometry]  # N×G×1×n → N×G×n
        self.pairs = [v.flatten(1, 2) for v in self.pairs]

    def lookup(self, disparity: Tensor, columns: Tensor, taps: Tensor) -> Tensor:
        """As :meth:`GeometryEncodingVolume.lookup`: B×(levels·T·(G+1))×h×w (a permuted view)."""
        b, h, w = self.shape
        n = b * h * w
        taps = taps.reshape(1, 1, -1)
        delta = disparity.reshape(n, 1, 1)
        x = columns.reshape(n, 1, 1)
        blocks = []
        for level in range(self.num_levels):
            scale = 2**level
            blocks.append(gather_linear(self.geometry[level], taps + delta / scale).reshape(b, h, w, -1))
            blocks.append(gather_linear(self.pairs[level], x / scale - delta / scale + taps).reshape(b, h, w, -1))
        return torch.cat(blocks, dim=-1).permute(0, 3, 1, 2)


class PixelRowVolume:
    """The pyramids of :class:`GeometryEncodingVolume` from the per-pixel group-wise volume, lookup as pixel rows.

    Args:
        pixel_volume: B×h×w×G×D group-wise volume in per-pixel layout
            (:func:`las2.models.cost_volume.groupwise_volume_pixels`), float32.
        left, right: B×C×h×w matching features p2 (float32).
        num_levels, radius: as :class:`GeometryEncodingVolume`.

    The pooled all-pairs level is ``left · pool(right)`` (pairs of right columns averaged before the product),
    equal in exact arithmetic to pooling the full all-pairs volume and half its work. :meth:`lookup` returns
    (B·h·w)×162 rows [geo_0 (g·T + t) | corr_0 (t) | geo_1 | corr_1] — the channels of
    :meth:`GeometryEncodingVolume.lookup`, pixel-major, so they feed a 1×1 convolution as a GEMM without a
    layout copy.
    """

    def __init__(self, pixel_volume: Tensor, left: Tensor, right: Tensor, num_levels: int = 2, radius: int = 4) -> None:
        b, h, w, g, d = pixel_volume.shape
        n = b * h * w
        self.num_levels = num_levels
        self.radius = radius
        self.shape = (b, h, w)
        self.geometry = [pixel_volume.view(n, g, 1, d)]
        right_levels = [right]
        for _ in range(1, num_levels):
            self.geometry.append(pool_pairs(self.geometry[-1]))
            right_levels.append(pool_pairs(right_levels[-1]))
        self.pairs = [all_pairs_correlation(left, r).reshape(n, 1, 1, -1) for r in right_levels]

    def lookup(self, disparity: Tensor, columns: Tensor, taps: Tensor) -> Tensor:
        """(B·h·w)×(levels·T·(G+1)) rows sampled around ``disparity`` (B×1×h×w); ``columns``, ``taps`` as
        :meth:`GeometryEncodingVolume.lookup`."""
        n = disparity.numel()
        delta = disparity.reshape(n, 1, 1, 1)
        x = columns.reshape(n, 1, 1, 1)
        blocks = []
        for level, (geo_volume, pair_volume) in enumerate(zip(self.geometry, self.pairs, strict=True)):
            scale = 2**level
            blocks.append(_sample(geo_volume, taps + delta / scale).reshape(n, -1))
            blocks.append(_sample(pair_volume, x / scale - delta / scale + taps).reshape(n, -1))
        return torch.cat(blocks, dim=1)


class GridSampleEncoding:
    """LAS2-H's geometry-encoding component (the reference): how the pass builds its volumes and samples them.

    - :meth:`correlate` (p2 features B×C×h×w → group-wise volume, B×G×D×h×w here),
    - :meth:`cost` (that volume → B×D×h×w group mean, the aggregation input),
    - :meth:`pyramid` (volume + features → an object whose ``lookup(disparity, columns, taps)`` gives the lookup
      features: :class:`GeometryEncodingVolume`, ``F.grid_sample``, B×162×h×w).

    Stateless; :class:`GatherEncoding` and :class:`PixelRowEncoding` are the export and CPU-inference variants
    (:meth:`las2.models.las2_h.LAS2H.use_inference_components`).
    """

    def correlate(self, left: Tensor, right: Tensor, num_disp: int, num_groups: int) -> Tensor:
        return groupwise_correlation(left, right, num_disp, num_groups)

    def cost(self, volume: Tensor) -> Tensor:
        return volume.mean(dim=1)

    def pyramid(self, volume: Tensor, left: Tensor, right: Tensor, num_levels: int, radius: int):
        return GeometryEncodingVolume(volume, left, right, num_levels, radius)


class GatherEncoding(GridSampleEncoding):
    """Export variant of :class:`GridSampleEncoding`: the lookup is :class:`GatherEncodingVolume`
    (GatherElements instead of GridSample; 18 % of LAS2-H's onnxruntime time at 384×1248)."""

    def pyramid(self, volume: Tensor, left: Tensor, right: Tensor, num_levels: int, radius: int):
        return GatherEncodingVolume(volume, left, right, num_levels, radius)


class PixelRowEncoding(GridSampleEncoding):
    """CPU-inference variant of :class:`GridSampleEncoding`, float32 volumes whatever the network's dtype.

    The group-wise volume is built directly in the per-pixel B×h×w×G×D layout the lookup samples (no permuted
    copy); its group mean is the aggregation input in channels-last layout; the lookup is
    :class:`PixelRowVolume` (pixel rows, pooled right features).
    """

    def correlate(self, left: Tensor, right: Tensor, num_disp: int, num_groups: int) -> Tensor:
        return groupwise_volume_pixels(left.float(), right.float(), num_disp, num_groups)

    def cost(self, volume: Tensor) -> Tensor:
        return volume.mean(dim=3).permute(0, 3, 1, 2)

    def pyramid(self, volume: Tensor, left: Tensor, right: Tensor, num_levels: int, radius: int):
        return PixelRowVolume(volume, left.float(), right.float(), num_levels, radius)
