"""Faster exact alternatives to the functional parts of the S/M/L forward pass (inference only).

Each function computes what its counterpart in ``las2.models`` computes, up to float summation order, and is
checked against it in ``tests/deploy/test_fast_ops.py``:

- :func:`correlation_band` ↔ ``las2.models.cost_volume.correlation_volume``: batched GEMMs over image rows
  (all pairs x, v of a row) and one strided read of the 48-wide band, instead of 48 shifted products, each
  reduced over channels, zero-padded and stacked.
- :func:`correlation_inplace` ↔ the same, writing each shifted product into a preallocated volume (no pad, no
  stack).
- :func:`softmax_context_upsample` ↔ ``softmax`` over the 9 logits followed by
  ``las2.models.upsampling.context_upsample``, in bands of rows (less memory, cache-friendly).
- :func:`normalize_image` ↔ ``las2.models.las2.ImageNormalizer`` in one pass, written in the compute dtype and
  memory format.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def correlation_inplace(left: Tensor, right: Tensor, num_disp: int = 48) -> Tensor:
    """C[b, d, y, x] = mean_c left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0.

    Args:
        left, right: B×C×h×w features (any memory format).
        num_disp: number of disparity hypotheses D.
    Returns:
        B×D×h×w contiguous volume.
    """
    b, c, h, w = left.shape
    volume = left.new_zeros(b, num_disp, h, w)
    for d in range(min(num_disp, w)):
        if d == 0:
            volume[:, 0] = (left * right).mean(dim=1)
        else:
            volume[:, d, :, d:] = (left[..., d:] * right[..., : w - d]).mean(dim=1)
    return volume


def correlation_band(left: Tensor, right: Tensor, num_disp: int = 48, rows_per_chunk: int = 8) -> Tensor:
    """Same volume as :func:`correlation_inplace`, from per-row GEMMs, returned in channels-last layout.

    For every image row y, P_y = L_y · R̃_yᵀ with L_y the w×C left pixels and R̃_y the right pixels (scaled by
    1/C) preceded by D zero rows, so P_y[x, x − d + D] = C[d, y, x] and the zero rows supply the x < d zeros.
    The D-wide band of each row is then read with one strided view (no per-disparity loop) and copied, in
    reversed d order, into a B×h×w×D buffer: the channels-last memory of the B×D×h×w volume that the
    aggregation consumes. Rows go ``rows_per_chunk`` at a time so the w×(w+D) products stay small (all rows at
    once would need B·h·w·(w+D) floats, 42 MB at 1248 px). Costs (w + D)/D times the multiply-adds of the
    direct form, at GEMM speed.

    Args:
        left, right: B×C×h×w features (channels-last input avoids transpose copies).
        num_disp: D.
        rows_per_chunk: image rows per batched GEMM.
    Returns:
        B×D×h×w volume (a channels-last tensor).
    """
    b, c, h, w = left.shape
    d = num_disp
    wide = w + d
    rows_l = left.permute(0, 2, 3, 1).reshape(b * h, w, c)
    rows_r = right.permute(0, 2, 3, 1).reshape(b * h, w, c)
    padded_r = torch.cat([rows_r.new_zeros(b * h, d, c), rows_r * (1.0 / c)], dim=1)  # (B·h)×(D+w)×C
    volume = left.new_empty(b * h, w, d)
    for r0 in range(0, b * h, rows_per_chunk):
        r1 = min(b * h, r0 + rows_per_chunk)
        products = torch.bmm(rows_l[r0:r1], padded_r[r0:r1].transpose(1, 2))  # n×w×(w+D), contiguous
        # band[r, x, k] = products[r, x, x + 1 + k] = C[d = D − 1 − k, y, x]
        band = products.as_strided((r1 - r0, w, d), (w * wide, wide + 1, 1), storage_offset=1)
        volume[r0:r1] = band.flip(-1)
    return volume.view(b, h, w, d).permute(0, 3, 1, 2)


def softmax_context_upsample(disparity: Tensor, logits: Tensor, rows_per_chunk: int = 16) -> Tensor:
    """softmax(logits over 9) then 3×3 context upsampling of ``disparity``, in bands of rows.

    out[Y, X] = Σ_{k=3i+j} softmax(logits)[k, Y, X] · q[⌊Y/s⌋ + i − 1, ⌊X/s⌋ + j − 1] (outside = 0).

    The logits are processed ``rows_per_chunk`` low-resolution rows at a time, each band brought to plain
    (NCHW) layout — a softmax over the channel axis is several times slower on channels-last memory — so the
    full-resolution softmax and product (each 9×H×W floats) are never materialised at once.

    Args:
        disparity: B×1×h×w map q in output units (4 × quarter-resolution disparity = pixels).
        logits: B×9×(s·h)×(s·w) pre-softmax weights, any memory format.
        rows_per_chunk: low-resolution rows per band.
    Returns:
        B×1×(s·h)×(s·w) float32, contiguous.
    """
    b, _, h, w = disparity.shape
    big_h, big_w = logits.shape[-2:]
    sy, sx = big_h // h, big_w // w
    padded = F.pad(disparity.float(), (1, 1, 1, 1))
    # B×9×h×w neighbours, k = 3i + j, built from nine shifted slices.
    neighbours = torch.stack([padded[:, 0, i : i + h, j : j + w] for i in range(3) for j in range(3)], dim=1)
    out = torch.empty(b, h, sy, w, sx, dtype=torch.float32, device=disparity.device)
    for y0 in range(0, h, rows_per_chunk):
        y1 = min(h, y0 + rows_per_chunk)
        rows = y1 - y0
        band = logits[:, :, y0 * sy : y1 * sy].float().contiguous()  # plain layout, one band at a time
        weights = torch.softmax(band, dim=1).view(b, 9, rows, sy, w, sx)
        weights.mul_(neighbours[:, :, y0:y1].view(b, 9, rows, 1, w, 1))
        torch.sum(weights, dim=1, out=out[:, y0:y1])
    return out.view(b, 1, big_h, big_w)


def correlation_gather(left: Tensor, right: Tensor, num_disp: int = 48) -> Tensor:
    """Same volume as :func:`correlation_band`, in export-friendly operations (MatMul + Gather, no loops).

    P = L · R̃ᵀ per image row (R̃: right pixels / C after D zero rows), then the band P[x, x + 1 + k] is read
    with a Gather of computed indices (k = D − 1 − d). One ONNX MatMul, Gather and a few reshapes replace the
    48 slices, products, reductions and pads of the model's loop; valid for dynamic sizes. Needs B·h·w·(w+D)
    floats for P.

    Args:
        left, right: B×C×h×w features.
        num_disp: D.
    Returns:
        B×D×h×w volume (a permuted view of a B×h×w×D tensor).
    """
    b, c, h, w = left.shape
    d = num_disp
    rows_l = left.permute(0, 2, 3, 1).reshape(b * h, w, c)
    rows_r = right.permute(0, 2, 3, 1).reshape(b * h, w, c) * (1.0 / c)
    padded_r = F.pad(rows_r, (0, 0, d, 0))  # (B·h)×(D+w)×C, D zero rows first
    products = torch.matmul(rows_l, padded_r.transpose(1, 2)).reshape(b * h, w * (w + d))
    x = torch.arange(w, device=left.device).unsqueeze(1)
    k = torch.arange(d - 1, -1, -1, device=left.device).unsqueeze(0)  # reversed: column j ↔ disparity j
    index = (x * (w + d + 1) + 1 + k).reshape(-1)  # products[r, x, x + D − d] for d = 0..D−1
    band = torch.index_select(products, 1, index)
    return band.reshape(b, h, w, d).permute(0, 3, 1, 2)


def softmax_channels(x: Tensor) -> Tensor:
    """Softmax over dim 1 written as max-shift, exp and sum (what ``torch.softmax`` computes, within 1 ulp).

    In ONNX this is ReduceMax / Sub / Exp / ReduceSum / Div over the channel axis, which onnxruntime runs far
    faster than its Softmax on a non-last axis (that one transposes the tensor twice).
    """
    shifted = x - x.amax(dim=1, keepdim=True)
    e = torch.exp(shifted)
    return e / e.sum(dim=1, keepdim=True)


def graph_disparity_regression(logits: Tensor) -> tuple[Tensor, Tensor]:
    """Soft-argmax disparity and the probabilities from B×D×h×w logits, with an integer ``arange``.

    Same values as ``las2.models.upsampling.disparity_regression`` with the softmax of
    :func:`softmax_channels`; the hypothesis values are an int64 range cast to the logits' dtype, so a float16
    graph stays valid ONNX. Returns (disparity B×1×h×w in quarter-resolution pixels, probabilities B×D×h×w).
    """
    prob = softmax_channels(logits)
    values = torch.arange(logits.shape[1], device=logits.device).to(prob.dtype).view(1, -1, 1, 1)
    return torch.sum(prob * values, dim=1, keepdim=True), prob


def graph_context_upsample(disparity: Tensor, logits: Tensor) -> Tensor:
    """:func:`softmax_context_upsample` without the Python loop over bands (for export; same values)."""
    b, _, h, w = disparity.shape
    big_h, big_w = logits.shape[-2:]
    sy, sx = big_h // h, big_w // w
    padded = F.pad(disparity.float(), (1, 1, 1, 1))
    neighbours = torch.cat([padded[:, :, i : i + h, j : j + w] for i in range(3) for j in range(3)], dim=1)
    weights = softmax_channels(logits.float()).reshape(b, 9, h, sy, w, sx)
    out = (weights * neighbours.reshape(b, 9, h, 1, w, 1)).sum(dim=1)
    return out.reshape(b, 1, big_h, big_w)


def normalize_image(image: Tensor, mean: Tensor, std: Tensor, dtype: torch.dtype, channels_last: bool) -> Tensor:
    """(image / 255 − mean) / std as one multiply-add, written as ``dtype`` in the requested memory format.

    Args:
        image: B×3×H×W RGB in 0..255.
        mean, std: 1×3×1×1 per-channel ImageNet statistics (of 0..1 images).
    Returns:
        B×3×H×W normalised image.
    """
    scale = 1.0 / (255.0 * std.float())
    shift = -mean.float() / std.float()
    out = torch.addcmul(shift, image.float(), scale)
    if channels_last:
        return out.to(dtype, memory_format=torch.channels_last)
    return out.to(dtype)
