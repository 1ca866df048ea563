"""Correlation cost volumes at 1/4 resolution, and the swappable correlation component of LAS2-S/M/L.

The reference volumes are built from D shifted products (one slice per disparity), never through ``unfold`` and
never materialising a B×C×h×w×D tensor, which keeps them cheap on the CPU and exportable to ONNX.

:class:`Correlation` is the component :class:`las2.models.las2.LAS2` calls for its cost volume. Its ``method``
names one of four implementations of the same volume, registered in the part slot ``"correlation"``
(:mod:`las2.models.parts`; equal up to float summation order, checked in ``tests/models/test_cost_volume.py``):

- ``"reference"``: :func:`correlation_volume` (the model's own; differentiable, fused backward in training);
- ``"band"``: :func:`correlation_band`, batched GEMMs over tiles of columns and one strided read of the D-wide band
  (fastest on CPU);
- ``"inplace"``: :func:`correlation_inplace`, the shifted products written into a preallocated volume;
- ``"gather"``: :func:`correlation_gather`, one MatMul + Gather, loop-free (the ONNX export's).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.parts import build_part, part_names, register_part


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


BAND_BACKWARD_ELEMENTS = 1 << 22  # band-matrix elements per chunk of rows in the backward (16 MB in fp32)


class _CorrelationFunction(torch.autograd.Function):
    """:func:`correlation_volume` with a hand-written backward (training only; the forward is the same code).

    Autograd's own backward of the 48 shifted products materialises, per disparity, the expanded mean
    gradient, both product gradients, a zero-padded slice gradient and an accumulation, about eight passes
    over a B×C×h×w tensor. Here the sums over the hypotheses are two batched GEMMs per image row, accumulated
    in fp32 (fp64 for fp64 inputs):

    ∂L/∂left[b, c, y, x] = Σ_d g[b, d, y, x] · right[b, c, y, x − d] / C
    ∂L/∂right[b, c, y, x − d] += g[b, d, y, x] · left[b, c, y, x] / C      (x ≥ d)

    For row y the gradient is written into a w × (w + D) band matrix G_y with G_y[x, x − d + D] = g[d, y, x] / C;
    then ∂left_y = G_y · [0_D; right_y] and ∂right_y = (G_yᵀ · left_y) without its first D rows (the right
    pixels x − d < 0, which the forward reads as zeros).
    """

    @staticmethod
    def forward(ctx, left: Tensor, right: Tensor, num_disp: int) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(left, right)
        ctx.num_disp = num_disp
        return _correlation(left, right, num_disp)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None, None]:  # type: ignore[override]
        left, right = ctx.saved_tensors
        b, channels, h, width = left.shape
        num_disp = ctx.num_disp
        acc = torch.promote_types(left.dtype, torch.float32)
        n_rows, wide = b * h, width + num_disp
        # per image row: the gradient at (x, hypothesis k = D − 1 − d), the order of the band's columns
        g_rows = (grad.to(acc) / channels).permute(0, 2, 3, 1).reshape(n_rows, width, num_disp).flip(-1)
        left_rows = left.to(acc).permute(0, 2, 3, 1).reshape(n_rows, width, channels)
        right_rows = right.to(acc).permute(0, 2, 3, 1).reshape(n_rows, width, channels)
        grad_left = left_rows.new_empty(n_rows, width, channels) if ctx.needs_input_grad[0] else None
        grad_right = left_rows.new_empty(n_rows, width, channels) if ctx.needs_input_grad[1] else None
        chunk = max(1, BAND_BACKWARD_ELEMENTS // (width * wide))
        for r0 in range(0, n_rows, chunk):
            r1 = min(n_rows, r0 + chunk)
            band = g_rows.new_zeros(r1 - r0, width, wide)
            # band[r, x, x + 1 + k] = g[d = D − 1 − k, y, x], i.e. column x − d + D
            band.as_strided((r1 - r0, width, num_disp), (width * wide, wide + 1, 1), 1).copy_(g_rows[r0:r1])
            if grad_left is not None:  # columns < D meet the zero rows [0_D; right]: skipped
                torch.bmm(band[:, :, num_disp:], right_rows[r0:r1], out=grad_left[r0:r1])
            if grad_right is not None:
                torch.bmm(band.transpose(1, 2)[:, num_disp:], left_rows[r0:r1], out=grad_right[r0:r1])

        def to_input(rows: Tensor | None, like: Tensor) -> Tensor | None:
            if rows is None:
                return None
            out = rows.view(b, h, width, channels).permute(0, 3, 1, 2).to(like.dtype)
            return out.contiguous() if like.is_contiguous() else out

        return to_input(grad_left, left), to_input(grad_right, right), None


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


def correlation_band(left: Tensor, right: Tensor, num_disp: int = 48, columns_per_tile: int = 48) -> Tensor:
    """Same volume as :func:`correlation_volume`, from batched GEMMs over tiles of columns, returned in
    channels-last layout.

    For a tile of T left pixels x₀ ≤ x < x₀ + T of every image row y, P = L · R̃ᵀ with L the T×C left pixels and
    R̃ the T + D right pixels x₀ − D ≤ x′ < x₀ + T (scaled by 1/C; the D zero rows before the image supply the
    x < d zeros), so P[x − x₀, x − d − x₀ + D] = C[d, y, x]. The D-wide band of P is read with one strided view
    (no per-disparity loop) and copied, in reversed d order, into a B×h×w×D buffer: the channels-last memory of
    the B×D×h×w volume that the aggregation consumes. One batched GEMM per tile covers all rows; it costs
    (T + D)/D times the multiply-adds of the direct form, at GEMM speed (whole rows, T = w, would cost
    (w + D)/D times).

    Args:
        left, right: B×C×h×w features (channels-last input avoids transpose copies).
        num_disp: D.
        columns_per_tile: T, left pixels per tile.
    Returns:
        B×D×h×w volume (a channels-last tensor).
    """
    b, c, h, w = left.shape
    d = num_disp
    rows_l = left.permute(0, 2, 3, 1).reshape(b * h, w, c)
    rows_r = right.permute(0, 2, 3, 1).reshape(b * h, w, c)
    padded_r = torch.cat([rows_r.new_zeros(b * h, d, c), rows_r * (1.0 / c)], dim=1)  # (B·h)×(D+w)×C
    volume = left.new_empty(b * h, w, d)
    for x0 in range(0, w, columns_per_tile):
        x1 = min(w, x0 + columns_per_tile)
        tile, wide = x1 - x0, x1 - x0 + d
        products = torch.bmm(rows_l[:, x0:x1], padded_r[:, x0 : x1 + d].transpose(1, 2))  # (B·h)×T×(T+D)
        # band[r, i, k] = products[r, i, i + 1 + k] = C[d = D − 1 − k, y, x₀ + i]
        band = products.as_strided((b * h, tile, d), (tile * wide, wide + 1, 1), storage_offset=1)
        volume[:, x0:x1] = band.flip(-1)
    return volume.view(b, h, w, d).permute(0, 3, 1, 2)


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


@register_part("correlation", "reference")
def _reference_volume(backward: str = "fused") -> Callable[[Tensor, Tensor, int], Tensor]:
    return partial(correlation_volume, backward=backward)


# the inference-only volumes have no backward to choose
register_part("correlation", "band")(lambda backward="fused": correlation_band)
register_part("correlation", "inplace")(lambda backward="fused": correlation_inplace)
register_part("correlation", "gather")(lambda backward="fused": correlation_gather)

CORRELATION_METHODS = part_names("correlation")
"""The implementations of the ``"correlation"`` slot: ``reference``, ``band``, ``inplace``, ``gather``."""


class Correlation(nn.Module):
    """The cost-volume component of LAS2-S/M/L: ``forward(left, right, num_disp)`` → B×D×h×w volume.

    C[b, d, y, x] = mean_c left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0, whatever the ``method``
    (see the module docstring). It has no parameters, so swapping it leaves the state dict unchanged.

    Args:
        method: a name of the ``"correlation"`` part slot (:data:`CORRELATION_METHODS`).
        backward: how ``"reference"`` is differentiated in training: ``"fused"`` (hand-written backward) or
            ``"autograd"``; the other methods are for inference.
        channels_last: return the volume in ``torch.channels_last`` memory (what a channels-last aggregation
            reads without a copy); otherwise contiguous.
    """

    def __init__(self, method: str = "reference", backward: str = "fused", channels_last: bool = False) -> None:
        super().__init__()
        if method not in CORRELATION_METHODS:
            raise ValueError(f"correlation method must be one of {CORRELATION_METHODS}, got {method!r}")
        self.method = method
        self.channels_last = channels_last
        self.backward = backward

    @property
    def backward(self) -> str:
        return self._backward

    @backward.setter
    def backward(self, value: str) -> None:
        self._backward = value
        self._volume = build_part("correlation", self.method, backward=value)

    def forward(self, left: Tensor, right: Tensor, num_disp: int) -> Tensor:
        """Args: ``left``, ``right`` B×C×h×w features at 1/4 resolution; ``num_disp`` D. Returns B×D×h×w."""
        volume = self._volume(left, right, num_disp)
        if self.channels_last:
            return volume.contiguous(memory_format=torch.channels_last)
        return volume.contiguous()

    def extra_repr(self) -> str:
        return f"method={self.method!r}, backward={self.backward!r}, channels_last={self.channels_last}"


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
