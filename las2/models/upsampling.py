"""Disparity regression at 1/4 resolution and learned 3×3 context upsampling to full resolution.

Beside the reference functions (:func:`disparity_regression`, :func:`context_upsample`) sit their variants,
registered as two part slots (:mod:`las2.models.parts`) that LAS2-S/M/L and LAS2-H fill by name:

- ``"regression"`` (B×D×h×w logits → disparity B×1×h×w in quarter-resolution pixels, probabilities B×D×h×w):
  ``"reference"`` :func:`disparity_regression`; ``"pixel_row"`` :func:`pixel_row_disparity_regression`
  (float32 over pixel rows: for bf16 / channels-last networks); ``"graph"`` :func:`graph_float32_regression`
  (explicit channel softmax, integer ``arange``, in float32: the ONNX export's).
- ``"upsample"`` ((disparity B×1×h×w in output units, logits B×9×H×W) → float32 B×1×H×W): ``"reference"``
  :func:`softmax_upsample`; ``"banded"`` :func:`softmax_context_upsample` (in bands of rows: less memory,
  faster on CPU); ``"graph"`` :func:`graph_context_upsample` (loop-free, explicit softmax: the ONNX export's).

All variants give the reference values up to float rounding (``tests/models/test_cost_volume.py``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.layers import ConvNormAct, instance_norm
from las2.models.neck import FPNLayer
from las2.models.parts import register_part


def disparity_regression(logits: Tensor) -> tuple[Tensor, Tensor]:
    """Soft-argmax over the disparity channels.

    Args:
        logits: B×D×h×w aggregation output.
    Returns:
        (disparity B×1×h×w in quarter-resolution pixels, in [0, D−1]; probabilities B×D×h×w).
    """
    prob = torch.softmax(logits, dim=1)
    values = torch.arange(logits.shape[1], device=prob.device).to(prob.dtype).view(1, -1, 1, 1)
    return torch.sum(prob * values, dim=1, keepdim=True), prob


def pixel_row_disparity_regression(logits: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`disparity_regression` in float32 over the pixel rows of channels-last logits.

    A channels-last B×D×h×w map is a (B·h·w)×D matrix: the softmax runs along its contiguous rows and the
    soft-argmax is one matrix-vector product with the hypothesis values. For bf16 channels-last logits this
    is faster than the channel softmax of a transposed float32 copy (one copy instead of a transpose, no
    strided reduction). Other layouts are copied into rows first.

    Args:
        logits: B×D×h×w aggregation output, any dtype and memory format.
    Returns:
        (disparity B×1×h×w float32 in quarter-resolution pixels; probabilities B×D×h×w float32, channels-last).
    """
    b, d, h, w = logits.shape
    rows = logits.permute(0, 2, 3, 1).reshape(b * h * w, d)
    prob = torch.softmax(rows, dim=1, dtype=torch.float32)  # read in its own dtype, computed in float32
    values = torch.arange(d, device=logits.device, dtype=torch.float32).view(d, 1)
    disparity = torch.mm(prob, values).view(b, h, w, 1).permute(0, 3, 1, 2)
    return disparity, prob.view(b, h, w, d).permute(0, 3, 1, 2)


def context_upsample(disparity: Tensor, weights: Tensor) -> Tensor:
    """Upsample a low-resolution map with per-pixel weights over its 3×3 neighbourhood.

    out[Y, X] = Σ_{k=3i+j} weights[k, Y, X] · q[⌊Y/s⌋ + i − 1, ⌊X/s⌋ + j − 1], neighbours outside the map = 0.

    Built from nine shifted slices and a reshape (no ``unfold``, no materialised 9×H×W neighbour map).

    Args:
        disparity: B×1×h×w map q, already in output units (e.g. 4 × quarter-resolution disparity = pixels).
        weights: B×9×(s·h)×(s·w) non-negative weights (softmax over the 9 channels), integer factor s.
    Returns:
        B×1×(s·h)×(s·w).
    """
    b, _, h, w = disparity.shape
    big_h, big_w = weights.shape[-2:]
    sy, sx = big_h // h, big_w // w
    padded = F.pad(disparity, (1, 1, 1, 1))
    neighbours = torch.cat([padded[:, :, i : i + h, j : j + w] for i in range(3) for j in range(3)], dim=1)
    weights = weights.reshape(b, 9, h, sy, w, sx)
    out = (weights * neighbours.reshape(b, 9, h, 1, w, 1)).sum(dim=1)
    return out.reshape(b, 1, big_h, big_w)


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
        # plain float32 layout, one band at a time, in one copy (cast and layout change together)
        band = logits[:, :, y0 * sy : y1 * sy].to(torch.float32, memory_format=torch.contiguous_format)
        weights = torch.softmax(band, dim=1).view(b, 9, rows, sy, w, sx)
        weights.mul_(neighbours[:, :, y0:y1].view(b, 9, rows, 1, w, 1))
        torch.sum(weights, dim=1, out=out[:, y0:y1])
    return out.view(b, 1, big_h, big_w)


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


def graph_float32_regression(logits: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`graph_disparity_regression` of the logits in float32 (a float16 graph's are cast first)."""
    return graph_disparity_regression(logits.float())


def softmax_upsample(disparity: Tensor, logits: Tensor) -> Tensor:
    """The reference final upsampling: softmax of the 9 logits B×9×H×W, in float32, then :func:`context_upsample`
    of ``disparity`` (B×1×h×w, in output units) → B×1×H×W."""
    return context_upsample(disparity, torch.softmax(logits, dim=1).float())


register_part("regression", "reference")(lambda: disparity_regression)
register_part("regression", "pixel_row")(lambda: pixel_row_disparity_regression)
register_part("regression", "graph")(lambda: graph_float32_regression)
register_part("upsample", "reference")(lambda: softmax_upsample)
register_part("upsample", "banded")(lambda: softmax_context_upsample)
register_part("upsample", "graph")(lambda: graph_context_upsample)


def build_context_head() -> tuple[nn.Module, nn.Module, nn.Module, nn.Module]:
    """Create (refine_1, stem_2, refine_2, refine_3) of the S/M/L upsampling head."""
    refine_1 = nn.Sequential(
        ConvNormAct(nn.Conv2d(40, 40, 3, 1, 1, bias=False), instance_norm(40), nn.LeakyReLU(0.01)),
        ConvNormAct(nn.Conv2d(40, 40, 3, 1, 1, bias=False), instance_norm(40), nn.ReLU()),
    )
    stem_2 = nn.Sequential(
        ConvNormAct(nn.Conv2d(3, 16, 3, 2, 1, bias=False), nn.BatchNorm2d(16), nn.LeakyReLU(0.01)),
        ConvNormAct(nn.Conv2d(16, 16, 3, 1, 1, bias=False), nn.BatchNorm2d(16), nn.ReLU()),
    )
    refine_2 = FPNLayer(40, 16)
    refine_3 = ConvNormAct(nn.ConvTranspose2d(16, 9, 4, 2, 1, bias=False))
    return refine_1, stem_2, refine_2, refine_3
