"""Disparity regression at 1/4 resolution and learned 3×3 context upsampling to full resolution."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.layers import ConvNormAct, instance_norm
from las2.models.neck import FPNLayer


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


def context_weights(
    refine_1: nn.Module,
    stem_2: nn.Module,
    refine_2: nn.Module,
    refine_3: nn.Module,
    left_p2: Tensor,
    left_image: Tensor,
) -> Tensor:
    """Upsampling weights B×9×H×W (float32, softmax over 9) from p2 (B×40×H/4×W/4) and the normalized image."""
    r1 = refine_1(left_p2)
    s2 = stem_2(left_image)
    logits = refine_3(refine_2(r1, s2))
    return torch.softmax(logits, dim=1).float()
