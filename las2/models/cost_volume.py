"""Correlation cost volumes at 1/4 resolution.

Both volumes are built from D shifted products (one slice per disparity), never through ``unfold`` and never
materialising a B×C×h×w×D tensor, which keeps them cheap on the CPU and exportable to ONNX.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def _shifted_products(left: Tensor, right: Tensor, num_disp: int, reduce) -> list[Tensor]:
    """For d = 0..num_disp-1: reduce(left[..., d:] * right[..., :w-d]) zero-padded back to width w on the left."""
    width = left.shape[-1]
    slices = []
    for d in range(num_disp):
        if d == 0:
            slices.append(reduce(left * right))
        elif d < width:
            product = reduce(left[..., d:] * right[..., : width - d])
            slices.append(F.pad(product, (d, 0)))
        else:  # disparity beyond the image: the right view contributes zeros only
            slices.append(torch.zeros_like(slices[0]))
    return slices


def correlation_volume(left: Tensor, right: Tensor, num_disp: int = 48) -> Tensor:
    """Plain correlation volume (mean over channels).

    C[b, d, y, x] = mean_c left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0.

    Args:
        left, right: B×C×h×w features at 1/4 resolution.
        num_disp: number of quarter-resolution disparity hypotheses D (48 for max disparity 192 px).
    Returns:
        B×D×h×w volume, contiguous, in the features' dtype.
    """
    slices = _shifted_products(left, right, num_disp, lambda t: t.mean(dim=1))
    return torch.stack(slices, dim=1).contiguous()


def groupwise_correlation(left: Tensor, right: Tensor, num_disp: int = 48, num_groups: int = 8) -> Tensor:
    """Group-wise correlation: channels split into ``num_groups`` contiguous groups, mean within each group.

    Gv[b, g, d, y, x] = mean_{c in group g} left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0.

    Args:
        left, right: B×C×h×w features (C divisible by ``num_groups``).
    Returns:
        B×G×D×h×w volume, contiguous. Its mean over G equals :func:`correlation_volume` (up to rounding).
    """
    b, c, h, w = left.shape
    if c % num_groups:
        raise ValueError(f"{c} channels cannot be split into {num_groups} groups")
    per_group = c // num_groups

    def reduce(t: Tensor) -> Tensor:
        return t.reshape(b, num_groups, per_group, h, t.shape[-1]).mean(dim=2)

    return torch.stack(_shifted_products(left, right, num_disp, reduce), dim=2).contiguous()
