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


def _correlation(left: Tensor, right: Tensor, num_disp: int) -> Tensor:
    slices = _shifted_products(left, right, num_disp, lambda t: t.mean(dim=1))
    return torch.stack(slices, dim=1).contiguous()


class _CorrelationFunction(torch.autograd.Function):
    """:func:`correlation_volume` with a hand-written backward (training only; the forward is the same code).

    Autograd's own backward of the 48 shifted products materialises, per disparity, the expanded mean
    gradient, both product gradients, a zero-padded slice gradient and an accumulation, about eight passes
    over a B×C×h×w tensor. Here each disparity costs two fused ``addcmul_`` into fp32 accumulators:

    ∂L/∂left[b, c, y, x] = Σ_d g[b, d, y, x] · right[b, c, y, x − d] / C
    ∂L/∂right[b, c, y, x − d] += g[b, d, y, x] · left[b, c, y, x] / C      (x ≥ d)
    """

    @staticmethod
    def forward(ctx, left: Tensor, right: Tensor, num_disp: int) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(left, right)
        ctx.num_disp = num_disp
        return _correlation(left, right, num_disp)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None, None]:  # type: ignore[override]
        left, right = ctx.saved_tensors
        channels, width = left.shape[1], left.shape[-1]
        g = grad.float() / channels
        left32, right32 = left.float(), right.float()
        grad_left = torch.zeros_like(left32) if ctx.needs_input_grad[0] else None
        grad_right = torch.zeros_like(right32) if ctx.needs_input_grad[1] else None
        for d in range(min(ctx.num_disp, width)):
            g_d = g[:, d : d + 1, :, d:]  # B×1×h×(w−d), broadcast over channels
            if grad_left is not None:
                grad_left[..., d:].addcmul_(g_d, right32[..., : width - d])
            if grad_right is not None:
                grad_right[..., : width - d].addcmul_(g_d, left32[..., d:])
        return (
            None if grad_left is None else grad_left.to(left.dtype),
            None if grad_right is None else grad_right.to(right.dtype),
            None,
        )


def _trace_or_compile() -> bool:
    return (
        torch.jit.is_tracing()
        or torch.jit.is_scripting()
        or torch.compiler.is_compiling()
        or torch.onnx.is_in_onnx_export()
    )


def correlation_volume(left: Tensor, right: Tensor, num_disp: int = 48, backward: str = "fused") -> Tensor:
    """Plain correlation volume (mean over channels).

    C[b, d, y, x] = mean_c left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0.

    When a gradient is needed (training) and ``backward="fused"``, the same forward runs inside
    :class:`_CorrelationFunction`, whose backward is several times cheaper than autograd's; ``"autograd"``
    differentiates the plain operations. Traced, scripted, compiled and exported graphs see the plain operations.

    Args:
        left, right: B×C×h×w features at 1/4 resolution.
        num_disp: number of quarter-resolution disparity hypotheses D (48 for max disparity 192 px).
        backward: ``"fused"`` or ``"autograd"`` (same values; the gradients agree to float rounding).
    Returns:
        B×D×h×w volume, contiguous, in the features' dtype.
    """
    if backward not in ("fused", "autograd"):
        raise ValueError(f"backward must be 'fused' or 'autograd', got {backward!r}")
    needs_grad = torch.is_grad_enabled() and (left.requires_grad or right.requires_grad)
    if backward == "fused" and needs_grad and not _trace_or_compile():
        return _CorrelationFunction.apply(left, right, num_disp)
    return _correlation(left, right, num_disp)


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


def groupwise_volume_pixels(left: Tensor, right: Tensor, num_disp: int, num_groups: int) -> Tensor:
    """The group-wise correlation volume laid out per pixel: B×h×w×G×D (D last).

    V[b, y, x, g, d] = mean_{c in group g} left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0 — the
    values of :func:`las2.models.cost_volume.groupwise_correlation` (B×G×D×h×w) in the layout the lookup reads
    (``V.reshape(B·h·w, G, 1, D)`` is a view) and whose mean over G is the aggregation input in channels-last
    layout. Inputs B×C×h×w, fastest channels-last (then B×h×w×C is a view). Used by LAS2-H's CPU-inference
    component :class:`las2.models.lookup.PixelRowEncoding`.
    """
    b, c, h, w = left.shape
    per_group = c // num_groups
    left_px, right_px = left.permute(0, 2, 3, 1), right.permute(0, 2, 3, 1)  # B×h×w×C
    volume = left.new_zeros(b, h, w, num_groups, num_disp)
    for d in range(min(num_disp, w)):
        product = left_px[:, :, d:] * right_px[:, :, : w - d]
        volume[:, :, d:, :, d] = product.view(b, h, w - d, num_groups, per_group).mean(dim=-1)
    return volume
