"""Inference-only replacements for LAS2 building blocks, built from trained modules.

Each class here is constructed from a trained module (in eval mode) and computes the same function with fewer
memory passes on the CPU. They hold copies of the weights (as buffers: they are not trainable) and work on
tensors in any memory format, fastest with ``torch.channels_last``: a channels-last B×C×H×W tensor is a
row-major (B·H·W)×C matrix, so a 1×1 convolution is one GEMM on a view, without a copy.

- :class:`GemmFasterNetBlock`: FasterNet block as GEMMs: BatchNorm folded into the first layer, whose input is
  never concatenated, GELU in place, the residual accumulated by the last; temporaries in a reused
  :class:`Workspace`.
- :class:`OneDNNFasterNetBlock`: the same block as two oneDNN inner products with the bias, GELU and residual
  fused into them (the bfloat16 fast path).
- :class:`OneDNNStripAttention`: the aggregation's strip attention with its three branch sums and its gate
  fused into oneDNN primitives (the bfloat16 fast path).
- :class:`ConvAct`: a convolution with its activation (ReLU, leaky ReLU, sigmoid, tanh) fused into one
  oneDNN primitive; :class:`ConvTransposeAct` the same for a transposed convolution.
- :class:`PhaseConvTranspose`: a ×2 transposed convolution as one dense 2×2 convolution and an interleave.
- :class:`GemmConv1x1`: any other 1×1 convolution as one GEMM.
- :class:`ReplicatePadConv`: a replicate-padded convolution as pad + convolution, both channels-last.
- :class:`FastInstanceNorm`: instance normalisation of channels-last maps (batch statistics for one image,
  column reductions over the pixel rows for several), keeping the memory format of its input.
- :class:`OneDNNImageNormalizer`: the input normaliser, uint8 → bfloat16 in one oneDNN call (the bfloat16 fast
  path).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from functools import partial
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.deploy.fuse import fold_conv_bn
from las2.deploy.precision import onednn_bf16_available
from las2.models.las2 import ImageNormalizer
from las2.models.parts import register_part


def as_rows(x: Tensor) -> Tensor:
    """View B×C×H×W as the (B·H·W)×C matrix of its pixels (a view for channels-last input, else a copy)."""
    return x.permute(0, 2, 3, 1).reshape(-1, x.shape[1])


def is_channels_last(x: Tensor) -> bool:
    """True for a tensor laid out channels-last (and not also plain-contiguous, as a 1×1 map or one channel is)."""
    return x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()


def from_rows(rows: Tensor, batch: int, height: int, width: int) -> Tensor:
    """Inverse of :func:`as_rows`: (B·H·W)×C rows → B×C×H×W in channels-last memory format (a view)."""
    return rows.view(batch, height, width, rows.shape[1]).permute(0, 3, 1, 2)


def fused_conv_available() -> bool:
    """Whether this torch build has oneDNN's convolution with a fused pointwise activation."""
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


def onednn_fusion_available() -> bool:
    """Whether this torch build has oneDNN's inner product and convolution with fused epilogues (x86/ARM CPU
    builds with oneDNN)."""
    return fused_conv_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")


def _onednn_ready(x: Tensor, weight: Tensor) -> bool:
    """True where a fused oneDNN primitive may run: CPU, float32/bfloat16 matching the weight (bfloat16 only where
    :func:`onednn_bf16_available`), no autocast, no gradients (the fused ops have no backward)."""
    return (
        x.device.type == "cpu"
        and x.dtype == weight.dtype
        and (x.dtype == torch.float32 or (x.dtype == torch.bfloat16 and onednn_bf16_available()))
        and not torch.is_autocast_enabled("cpu")
        and not torch.is_grad_enabled()
    )


def chunk_rows(rows: int, hidden: int, chunk_elements: int | None) -> int:
    """Rows per chunk so that a chunk of hidden activations has about ``chunk_elements`` elements (all rows
    when ``chunk_elements`` is None)."""
    if chunk_elements is None or rows * hidden <= chunk_elements:
        return max(1, rows)
    chunks = -(-rows * hidden // chunk_elements)
    return -(-rows // chunks)  # chunks of equal size (the last one at most ``chunks`` rows shorter)


def _pack_conv(weight: Tensor, input_size: list[int], geometry: tuple) -> Tensor:
    padding, stride, dilation, groups = geometry
    return torch.ops.mkldnn._reorder_convolution_weight(weight, padding, stride, dilation, groups, input_size)


def _pack_conv_transpose(weight: Tensor, input_size: list[int], geometry: tuple) -> Tensor:
    padding, output_padding, stride, dilation, groups = geometry
    return torch.ops.mkldnn._reorder_convolution_transpose_weight(
        weight, padding, output_padding, stride, dilation, groups, input_size
    )


def fasternet_weights(block: nn.Module) -> tuple[Tensor, Tensor, Tensor, Tensor, int]:
    """(PConv weight c×c×3×3, W1 hidden×dim, b1 hidden, W2 dim×hidden, c) of a trained FasterNet block, with
    its BatchNorm folded into W1 and b1 (input order of W1: [PConv(x₁), x₂])."""
    mixing = block.spatial_mixing
    conv1, bn, act, conv2 = block.mlp
    if not isinstance(act, nn.GELU) or act.approximate != "none":
        raise ValueError("a FasterNet block for inference needs an exact (erf) GELU between its 1×1 convolutions")
    first = nn.Conv2d(conv1.in_channels, conv1.out_channels, 1, bias=False)
    first.weight = nn.Parameter(conv1.weight.detach().clone(), requires_grad=False)
    if isinstance(bn, nn.BatchNorm2d):
        fold_conv_bn(first, bn)
    w1 = first.weight.detach()[:, :, 0, 0].contiguous()
    b1 = first.bias.detach().clone() if first.bias is not None else torch.zeros(w1.shape[0])
    w2 = conv2.weight.detach()[:, :, 0, 0].contiguous()
    return mixing.partial_conv3.weight.detach().clone(), w1, b1, w2, int(mixing.dim_conv)


# The FasterNet blocks compute their hidden activations in chunks of pixel rows of about this many elements
# (2 MB in bf16, 4 MB in fp32) instead of all at once (up to 29952×192 at 384×1248): the peak memory of a block
# drops by the rest of the hidden map, and the heap fragments less. Each chunk is a GEMM, a GELU and a GEMM of its
# own: larger chunks are a little faster for LAS2-M but let the heap grow over many calls (docs/deployment.md).
HIDDEN_CHUNK_ELEMENTS = 1 << 20

# The bf16 oneDNN blocks (:class:`OneDNNFasterNetBlock`) take larger chunks (8 MB in bf16): their chunks are
# separate primitive calls whose outputs are copied into the block's output, so smaller chunks cost time while
# the peak memory barely changes (``docs/deployment.md``). Only the 1/4-resolution
# cost-aggregation blocks (29952×192 hidden values at 384×1248) are split there; larger images split more.
ONEDNN_HIDDEN_CHUNK_ELEMENTS = 4 << 20

# Temporaries smaller than this (elements) are allocated normally: the allocator serves them from its own
# free lists without page faults, and a fresh buffer measured as fast or faster.
WORKSPACE_MIN_ELEMENTS = 1 << 20


class Workspace:
    """Scratch memory reused by consecutive layers of one model (one buffer per thread and slot).

    Large temporaries that die inside a layer (a chunk of a FasterNet block's hidden activations, about
    :data:`HIDDEN_CHUNK_ELEMENTS` floats) are written into a kept buffer instead of fresh allocations: a fresh
    multi-megabyte allocation costs page faults on every call, because the allocator hands such blocks back to
    the OS when freed.
    Layers run one after another, so one buffer per slot is enough; buffers are per thread, so a model may be
    called from several threads at once.
    """

    def __init__(self) -> None:
        self._local = threading.local()

    def get(self, slot: str, rows: int, cols: int, like: Tensor) -> Tensor:
        """A rows×cols uninitialised tensor (``like``'s dtype and device) backed by the slot's buffer."""
        buffers = self._local.__dict__.setdefault("buffers", {})
        key = (slot, like.dtype, like.device)
        buffer = buffers.get(key)
        if buffer is None or buffer.numel() < rows * cols:
            buffer = torch.empty(rows * cols, dtype=like.dtype, device=like.device)
            buffers[key] = buffer
        return buffer[: rows * cols].view(rows, cols)

    def clear(self) -> None:
        """Release this thread's buffers."""
        self._local.__dict__.pop("buffers", None)

    def __deepcopy__(self, memo: dict) -> Workspace:
        return Workspace()  # buffers are scratch: a copy starts empty


@register_part("fasternet_block", "gemm")
class GemmFasterNetBlock(nn.Module):
    """y = x + W2 · GELU(W1 · cat[PConv(x₁), x₂] + b1), computed as GEMMs on the pixel matrix.

    Built from a trained ``las2.models.layers.FasterNetBlock`` (``spatial_mixing.partial_conv3`` then
    ``mlp = [Conv1×1, BN, GELU, Conv1×1]``). The BatchNorm is folded into W1 and b1. W1 is split by its input
    channels into W1ₘ (the PConv output) and W1ᵣ (the untouched channels x₂), so the concatenated input is
    never built: hidden = b1 + x₂ · W1ᵣᵀ, then += PConv(x₁) · W1ₘᵀ, both GEMMs reading their operands where
    they lie (x₂ is a column slice of the pixel matrix). GELU runs in place; the residual is the accumulator
    of the last GEMM. With a :class:`Workspace`, a block whose hidden map has at least
    ``min_workspace_elements`` elements runs its rows in chunks of about ``chunk_elements`` hidden activations
    (None: all at once), each chunk's hidden activations in a reused buffer. With ``overwrite_input`` the
    residual sum is written into the input's own memory (the block returns that tensor; no copy of x into a
    new output): only for an input that nothing else reads afterwards (see
    ``las2.deploy.inference.mark_input_overwrites``). Input and output B×dim×H×W (output channels-last).
    Exact up to float summation order (≈1e-6 relative).
    """

    def __init__(
        self,
        block: nn.Module,
        workspace: Workspace | None = None,
        min_workspace_elements: int = WORKSPACE_MIN_ELEMENTS,
        chunk_elements: int | None = HIDDEN_CHUNK_ELEMENTS,
        overwrite_input: bool = False,
    ) -> None:
        super().__init__()
        self.min_workspace_elements = int(min_workspace_elements)
        self.chunk_elements = chunk_elements
        self.overwrite_input = bool(overwrite_input)
        pconv_weight, w1, bias, w2, self.dim_conv = fasternet_weights(block)
        self.workspace = workspace
        self.pconv = nn.Conv2d(self.dim_conv, self.dim_conv, 3, 1, 1, bias=False)
        self.pconv.weight = nn.Parameter(pconv_weight, requires_grad=False)
        c = self.dim_conv
        self.register_buffer("w1_mixed_t", w1[:, :c].t().contiguous())  # c × hidden
        self.register_buffer("w1_rest_t", w1[:, c:].t().contiguous())  # (dim − c) × hidden
        self.register_buffer("b1", bias.contiguous())  # hidden
        self.register_buffer("w2_t", w2.t().contiguous())  # hidden × dim

    def forward(self, x: Tensor) -> Tensor:
        b, d, h, w = x.shape
        c = self.dim_conv
        n = b * h * w
        rows = as_rows(x)
        mixed = as_rows(self.pconv(x[:, :c]))
        if x.dtype != self.b1.dtype or torch.is_autocast_enabled(x.device.type) or torch.is_grad_enabled():
            # out of place, in the input's dtype (autocast casts each GEMM itself)
            w1_mixed, w1_rest, b1, w2 = (t.to(x.dtype) for t in (self.w1_mixed_t, self.w1_rest_t, self.b1, self.w2_t))
            hidden = torch.addmm(b1, rows[:, c:], w1_rest) + torch.mm(mixed, w1_mixed)
            return from_rows(torch.addmm(rows, F.gelu(hidden), w2), b, h, w)
        hidden_dim = self.b1.shape[0]
        chunked = self.workspace is not None and n * hidden_dim >= self.min_workspace_elements
        step = chunk_rows(n, hidden_dim, self.chunk_elements) if chunked else n
        # each chunk reads its rows of x₂ (first GEMM) before its rows of the output are written (last GEMM)
        out = rows if self.overwrite_input else torch.empty_like(rows)
        for start in range(0, n, step):
            stop = min(n, start + step)
            if chunked:
                hidden = self.workspace.get("hidden", stop - start, hidden_dim, x)
                torch.addmm(self.b1, rows[start:stop, c:], self.w1_rest_t, out=hidden)
            else:
                hidden = torch.addmm(self.b1, rows[start:stop, c:], self.w1_rest_t)
            hidden.addmm_(mixed[start:stop], self.w1_mixed_t)
            torch.ops.aten.gelu_(hidden)
            torch.addmm(rows[start:stop], hidden, self.w2_t, out=out[start:stop])  # in place: no copy
        return from_rows(out, b, h, w)


@register_part("fasternet_block", "onednn")
class OneDNNFasterNetBlock(nn.Module):
    """y = x + W2 · GELU(W1 · cat[PConv(x₁), x₂] + b1) as two oneDNN inner products with fused epilogues.

    Built from a trained ``las2.models.layers.FasterNetBlock`` like :class:`GemmFasterNetBlock` (BatchNorm
    folded into W1 and b1). The first inner product adds the bias and applies GELU to its output tile, the
    second adds the residual x: the hidden activations are written once and read once, with no separate GELU,
    bias or residual pass over memory. This is the block of the bfloat16 fast path (in fp32 it is not faster
    than :class:`GemmFasterNetBlock`). Where the fused primitives cannot run (no oneDNN, autocast, gradients,
    mismatched dtype) the same function runs as plain ``F.linear`` calls. The rows run in chunks of about
    ``chunk_elements`` hidden activations (None: all at once). Input and output B×dim×H×W (output channels-last).
    """

    def __init__(self, block: nn.Module, chunk_elements: int | None = ONEDNN_HIDDEN_CHUNK_ELEMENTS) -> None:
        super().__init__()
        self.chunk_elements = chunk_elements
        pconv_weight, w1, b1, w2, self.dim_conv = fasternet_weights(block)
        self.pconv = nn.Conv2d(self.dim_conv, self.dim_conv, 3, 1, 1, bias=False)
        self.pconv.weight = nn.Parameter(pconv_weight, requires_grad=False)
        self.register_buffer("w1", w1)  # hidden × dim
        self.register_buffer("b1", b1)  # hidden
        self.register_buffer("w2", w2)  # dim × hidden
        self.fused = onednn_fusion_available()

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        c = self.dim_conv
        rows = as_rows(x)
        mixed = as_rows(self.pconv(x[:, :c]))
        if not (self.fused and _onednn_ready(rows, self.w1)):
            w1, b1, w2 = (t.to(rows.dtype) for t in (self.w1, self.b1, self.w2))
            inputs = torch.cat([mixed, rows[:, c:]], dim=1)
            return from_rows(rows + F.linear(F.gelu(F.linear(inputs, w1, b1)), w2), b, h, w)
        n = rows.shape[0]
        step = chunk_rows(n, self.w1.shape[0], self.chunk_elements)
        if step >= n:
            return from_rows(self._fused_rows(mixed, rows), b, h, w)
        out = torch.empty_like(rows)
        for start in range(0, n, step):
            out[start : start + step] = self._fused_rows(mixed[start : start + step], rows[start : start + step])
        return from_rows(out, b, h, w)

    def _fused_rows(self, mixed: Tensor, rows: Tensor) -> Tensor:
        """rows + W2 · GELU(W1 · [mixed | rows[:, c:]] + b1) for a block of pixel rows, in two fused primitives."""
        inputs = torch.cat([mixed, rows[:, self.dim_conv :]], dim=1)
        hidden = torch.ops.mkldnn._linear_pointwise(inputs, self.w1, self.b1, "gelu", [], "none")
        return torch.ops.mkldnn._linear_pointwise.binary(hidden, rows, self.w2, None, "add")


@register_part("strip_attention", "onednn")
class OneDNNStripAttention(nn.Module):
    """``las2.models.aggregation.StripAttention`` with its sums and its gate inside oneDNN primitives.

    a = Conv1×1(guide); s = a + Σ_k V_k(H_k(a)) over the strips k = 7, 11, 21 (depthwise 1×k then k×1); returns
    Conv1×1(s) ⊙ cost. The first vertical strip convolution adds ``a`` inside its primitive, the next two
    accumulate into that sum in place, and the final 1×1 convolution multiplies by ``cost`` in its epilogue:
    no separate add or multiply pass over the B×C×h×w maps. Built from a trained strip attention after the
    inference transforms (its 1×1 convolutions may be :class:`GemmConv1x1`). Where the fused primitives cannot
    run, the same function runs as plain convolutions. Inputs cost B×C×h×w, guide B×C_guide×h×w; output
    B×C×h×w channels-last.
    """

    def __init__(self, attention: nn.Module) -> None:
        super().__init__()
        self.conv0 = attention.conv0
        self.horizontal = nn.ModuleList([getattr(attention, f"conv{i}_1") for i in range(3)])
        self.vertical = nn.ModuleList([ConvAct(getattr(attention, f"conv{i}_2")) for i in range(3)])
        conv3 = attention.conv3
        if isinstance(conv3, GemmConv1x1):
            weight, bias = conv3.weight_t.detach().t(), conv3.bias
        else:
            weight, bias = conv3.weight.detach()[:, :, 0, 0], conv3.bias
        self.register_buffer("gate_weight", weight.contiguous())  # C_out × C_in
        self.register_buffer("gate_bias", bias.detach().clone())
        self.fused = onednn_fusion_available()

    def forward(self, cost: Tensor, guide: Tensor) -> Tensor:
        a = self.conv0(guide)
        # each horizontal strip is computed just before its vertical convolution: one strip map alive at a time
        horizontal, vertical = self.horizontal, self.vertical
        if self.fused and _onednn_ready(a, self.gate_weight):
            binary = torch.ops.mkldnn._convolution_pointwise.binary
            total = binary(horizontal[0](a), a, *vertical[0].fused_args(a), "add", None, None, [], "")
            for index in (1, 2):
                torch.ops.mkldnn._convolution_pointwise_.binary(
                    total, horizontal[index](a), *vertical[index].fused_args(a), "add", None, None, [], ""
                )
            b, _, h, w = total.shape
            rows = torch.ops.mkldnn._linear_pointwise.binary(
                as_rows(total), as_rows(cost), self.gate_weight, self.gate_bias, "mul"
            )
            return from_rows(rows, b, h, w)
        total = a
        for strip, conv in zip(horizontal, vertical, strict=True):
            total = total + conv(strip(a))
        b, _, h, w = total.shape
        gate = F.linear(as_rows(total), self.gate_weight.to(a.dtype), self.gate_bias.to(a.dtype))
        return from_rows(gate * as_rows(cost), b, h, w)


_ACTIVATIONS = {
    "relu": torch.relu,
    "leaky_relu": F.leaky_relu,
    "sigmoid": torch.sigmoid,
    "tanh": torch.tanh,
    "none": lambda x, *_: x,
}
ACTIVATIONS = tuple(_ACTIVATIONS)
"""Activations :class:`ConvAct` fuses into its convolution."""


def _activation_args(owner: str, conv: nn.Module, act: str, negative_slope: float) -> tuple[str, list[float]]:
    """(act, its oneDNN scalars) for :class:`ConvAct` / :class:`ConvTransposeAct`, after checking ``act`` and that
    ``conv`` is zero-padded with numeric padding."""
    if act not in _ACTIVATIONS:
        raise ValueError(f"act must be one of {list(ACTIVATIONS)}, got {act!r}")
    if conv.padding_mode != "zeros" or isinstance(conv.padding, str):
        raise ValueError(f"{owner} needs a zero-padded {type(conv).__name__} with numeric padding")
    return act, [float(negative_slope)] if act == "leaky_relu" else []


class _BlockedWeightConv(nn.Module):
    """Base of :class:`ConvAct` and :class:`ConvTransposeAct`: a ``weight`` buffer that the fused oneDNN
    primitive uses in oneDNN's blocked layout, kept as that one copy.

    On the first fused call the plain weight is blocked (``pack(weight, input_size)``, for that input's size;
    other sizes still run, oneDNN then reorders as it would for a plain weight). If the plain weight can be
    rebuilt exactly from the blocked one (``to_dense``; checked once), the plain buffer is released (``weight``
    becomes an empty tensor of its dtype): one copy of the weight in memory, not two. The plain tensor is
    rebuilt wherever it is needed: the plain path (autocast, gradients, another dtype), ``state_dict``,
    ``copy.deepcopy`` / pickling and ``.to()``-style moves. A new weight (assignment, ``load_state_dict``, an
    in-place change of a kept plain weight) is blocked again on the next call. The outputs are bit-identical
    to those of the plain weight.
    """

    weight: Tensor

    def _init_conv(self, conv: nn.Module, act: str, negative_slope: float) -> None:
        """The activation and the geometry (padding, stride, dilation, groups) of the trained ``conv``."""
        self.act, self.scalars = _activation_args(type(self).__name__, conv, act, negative_slope)
        self.padding = list(conv.padding)
        self.stride = list(conv.stride)
        self.dilation = list(conv.dilation)
        self.groups = int(conv.groups)

    def _init_blocked(self, pack: Callable[[Tensor, list[int]], Tensor]) -> None:
        self._pack = pack
        self._blocked: Tensor | None = None
        self._blocked_from: tuple[Tensor, int | None] | None = None  # the plain weight it was made from, if kept
        self.weight_shape = tuple(self.weight.shape)

    def _unblock(self, blocked: Tensor) -> Tensor:
        """The plain weight from the blocked one (what ``to_dense`` gives for convolutions)."""
        return blocked.to_dense()

    def _released(self) -> bool:
        return self._blocked is not None and self.weight.numel() == 0

    def blocked_weight(self, input_size: list[int] | torch.Size) -> Tensor:
        """The weight in oneDNN's blocked layout (made from the plain weight on first use)."""
        plain = self.weight
        version = None if plain.is_inference() else plain._version  # inference tensors have no version
        source = self._blocked_from
        kept = source is not None and source[0] is plain and source[1] == version
        if self._blocked is not None and (self._released() or kept):
            return self._blocked
        blocked = self._pack(plain, list(input_size))
        self._blocked = blocked  # set before the plain weight goes: a concurrent caller sees one of them
        self.weight_shape = tuple(plain.shape)
        if torch.equal(self._unblock(blocked), plain):
            self._blocked_from = None
            self.weight = plain.new_empty(0)
        else:  # a layout to_dense does not invert: keep both copies
            self._blocked_from = (plain, version)
        return blocked

    def plain_weight(self) -> Tensor:
        """The weight in its plain layout (rebuilt from the blocked copy once that is the only one)."""
        return self._unblock(self._blocked).contiguous() if self._released() else self.weight

    def _materialize(self) -> None:
        if self._released():
            self.weight = self.plain_weight()
        self._blocked = self._blocked_from = None

    def _apply(self, fn: Any, recurse: bool = True) -> nn.Module:
        self._materialize()  # dtype / device moves act on the plain weight
        return super()._apply(fn, recurse)

    def _save_to_state_dict(self, destination: dict, prefix: str, keep_vars: bool) -> None:
        super()._save_to_state_dict(destination, prefix, keep_vars)
        if self._released():
            destination[prefix + "weight"] = self.plain_weight()

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any) -> None:
        self._materialize()
        super()._load_from_state_dict(state_dict, prefix, *args)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if self._released():
            state["_buffers"] = {**state["_buffers"], "weight": self.plain_weight()}
        state["_blocked"] = state["_blocked_from"] = None
        return state

    def extra_repr(self) -> str:
        slope = f", negative_slope={self.scalars[0]}" if self.scalars else ""
        return f"{self.weight_shape}, act={self.act}{slope}, fused={self.fused}"


class ConvAct(_BlockedWeightConv):
    """act(conv(x)) for a trained ``nn.Conv2d`` (zero padding), ``act`` one of :data:`ACTIVATIONS`.

    On the CPU, outside autocast and for float32/bfloat16 input, the activation is fused into the oneDNN
    convolution; otherwise it is a plain convolution then the activation. ``weight`` may be given to replace
    the convolution's (e.g. with reordered input channels), ``bias`` its bias, ``use_bias=False`` drops it;
    ``negative_slope`` is leaky ReLU's slope. Input/output B×C×H×W (channels-last preferred).
    """

    def __init__(
        self,
        conv: nn.Conv2d,
        act: str = "none",
        weight: Tensor | None = None,
        bias: Tensor | None = None,
        use_bias: bool = True,
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        self._init_conv(conv, act, negative_slope)
        w = (conv.weight if weight is None else weight).detach().clone()
        b = (conv.bias if bias is None else bias) if use_bias else None
        self.register_buffer("weight", w.contiguous())  # plain layout until the fused primitive blocks it
        self.register_buffer("bias", None if b is None else b.detach().clone())
        self.fused = fused_conv_available()
        self._init_blocked(partial(_pack_conv, geometry=(self.padding, self.stride, self.dilation, self.groups)))

    def fused_args(self, x: Tensor) -> tuple:
        """(blocked weight, bias, padding, stride, dilation, groups): the convolution's arguments to a oneDNN
        ``_convolution_pointwise`` call on ``x`` (for callers that fuse other epilogues)."""
        bias = None if self.bias is None else self.bias.to(x.dtype)
        return self.blocked_weight(x.shape), bias, self.padding, self.stride, self.dilation, self.groups

    def forward(self, x: Tensor, add: Tensor | None = None) -> Tensor:
        """act(conv(x) + add); ``add`` (optional) has the output's shape."""
        if self.fused and _onednn_ready(x, self.weight) and (add is None or self.act == "relu"):
            args = self.fused_args(x)
            if add is None:
                return torch.ops.mkldnn._convolution_pointwise(x, *args, self.act, self.scalars, "")
            # oneDNN fuses add then ReLU (other activations after an add are not fused)
            return torch.ops.mkldnn._convolution_pointwise.binary(x, add, *args, "add", None, "relu", [], "")
        weight = self.plain_weight().to(x.dtype)
        bias = None if self.bias is None else self.bias.to(x.dtype)
        y = F.conv2d(x, weight, bias, self.stride, self.padding, self.dilation, self.groups)
        if add is not None:
            y = y + add
        return _ACTIVATIONS[self.act](y, *self.scalars)


class ConvTransposeAct(_BlockedWeightConv):
    """act(conv_transpose(x)) for a trained ``nn.ConvTranspose2d`` (zero padding), ``act`` one of
    :data:`ACTIVATIONS` (``"none"``: the bare transposed convolution).

    On the CPU, outside autocast and for float32/bfloat16 input, this is one oneDNN deconvolution primitive with
    the activation in its epilogue; otherwise ``F.conv_transpose2d`` then the activation. The weight is
    ``nn.ConvTranspose2d``'s C_in×C_out/g×k×k, blocked for oneDNN on the first fused call (see the base class).
    Input/output B×C×H×W (channels-last preferred).
    """

    def __init__(self, conv: nn.ConvTranspose2d, act: str = "none", negative_slope: float = 0.01) -> None:
        super().__init__()
        self._init_conv(conv, act, negative_slope)
        self.register_buffer("weight", conv.weight.detach().clone().contiguous())  # C_in × C_out/g × k × k
        self.register_buffer("bias", None if conv.bias is None else conv.bias.detach().clone())
        self.output_padding = list(conv.output_padding)
        self.fused = fused_conv_available() and hasattr(torch.ops.mkldnn, "_convolution_transpose_pointwise")
        geometry = (self.padding, self.output_padding, self.stride, self.dilation, self.groups)
        self._init_blocked(partial(_pack_conv_transpose, geometry=geometry))

    def _unblock(self, blocked: Tensor) -> Tensor:
        # oneDNN holds a transposed convolution's weight output-major; for one group that is a transpose
        return blocked.to_dense().transpose(0, 1) if self.groups == 1 else blocked.to_dense()

    def forward(self, x: Tensor) -> Tensor:
        bias = None if self.bias is None else self.bias.to(x.dtype)
        if self.fused and _onednn_ready(x, self.weight):
            return torch.ops.mkldnn._convolution_transpose_pointwise(
                x, self.blocked_weight(x.shape), bias, self.padding, self.output_padding, self.stride,
                self.dilation, self.groups, self.act, self.scalars, "",
            )  # fmt: skip
        weight = self.plain_weight().to(x.dtype)
        y = F.conv_transpose2d(
            x, weight, bias, self.stride, self.padding, self.output_padding, self.groups, self.dilation
        )
        return _ACTIVATIONS[self.act](y, *self.scalars)


def is_phase_decomposable(conv: nn.Module) -> bool:
    """True for a plain ``nn.ConvTranspose2d`` with kernel 4, stride 2, padding 1 (the ×2 upsampling form), no
    output padding, dilation or groups, zero padding: the form :class:`PhaseConvTranspose` computes."""
    return (
        type(conv) is nn.ConvTranspose2d
        and tuple(conv.kernel_size) == (4, 4)
        and tuple(conv.stride) == (2, 2)
        and tuple(conv.padding) == (1, 1)
        and tuple(conv.output_padding) == (0, 0)
        and tuple(conv.dilation) == (1, 1)
        and conv.groups == 1
        and conv.padding_mode == "zeros"
    )


class PhaseConvTranspose(nn.Module):
    """A 4×4, stride-2, padding-1 transposed convolution as one 2×2 convolution with four times the output
    channels, then an interleave of its four output phases.

    Output pixel (2i − 1 + p, 2j − 1 + q), p, q ∈ {0, 1}, depends on the 2×2 input window whose top-left pixel
    is (i − 1, j − 1): each window of the once-padded input yields one 2×2 block of outputs. So a 2×2
    convolution (padding 1) with output channels (p, q, c) computes every output with the transposed
    convolution's own multiply-adds, on a dense shape oneDNN runs at full rate, and four strided copies put
    the phases in place (dropping the outermost half-blocks). Worth it where the transposed convolution has
    few output channels (oneDNN's deconvolution is slow there, e.g. the 9 upsampling logits of the context
    head). Built from a trained ``nn.ConvTranspose2d`` (see :func:`is_phase_decomposable`). Input B×C_in×h×w,
    output B×C_out×2h×2w in the input's memory format. Same function up to float summation order.
    """

    def __init__(self, conv: nn.ConvTranspose2d) -> None:
        super().__init__()
        if not is_phase_decomposable(conv):
            raise ValueError("PhaseConvTranspose needs a ConvTranspose2d(kernel 4, stride 2, padding 1), one group")
        weight = conv.weight.detach()  # C_in × C_out × 4 × 4
        self.out_channels = int(weight.shape[1])
        # the window's tap (a, b) reaches output phase (p, q) through kernel tap (2 + p − 2a, 2 + q − 2b)
        taps = torch.arange(2)
        rows = (2 + taps[:, None] - 2 * taps[None, :]).tolist()  # rows[p][a]
        phases = [weight[:, :, rows[p]][:, :, :, rows[q]] for p in range(2) for q in range(2)]  # C_in×C_out×2×2
        stacked = torch.stack(phases).permute(0, 2, 1, 3, 4).reshape(4 * self.out_channels, -1, 2, 2)
        self.register_buffer("weight", stacked.contiguous())  # 4·C_out × C_in × 2 × 2, channel (p, q, c)
        bias = None if conv.bias is None else conv.bias.detach().repeat(4)
        self.register_buffer("bias", bias)

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        c = self.out_channels
        bias = None if self.bias is None else self.bias.to(x.dtype)
        windows = F.conv2d(x, self.weight.to(x.dtype), bias, padding=1).unflatten(1, (2, 2, c))  # B×2×2×C×(h+1)×(w+1)
        layout = torch.channels_last if is_channels_last(x) else torch.contiguous_format
        out = torch.empty(b, c, 2 * h, 2 * w, dtype=windows.dtype, device=x.device, memory_format=layout)
        out[:, :, 0::2, 0::2] = windows[:, 1, 1, :, :h, :w]
        out[:, :, 0::2, 1::2] = windows[:, 1, 0, :, :h, 1:]
        out[:, :, 1::2, 0::2] = windows[:, 0, 1, :, 1:, :w]
        out[:, :, 1::2, 1::2] = windows[:, 0, 0, :, 1:, 1:]
        return out


class GemmConv1x1(nn.Module):
    """A 1×1, stride-1, ungrouped convolution as one GEMM on the pixel rows (bias added by the GEMM).

    Built from a trained ``nn.Conv2d``. Input B×C_in×H×W (any format; channels-last avoids a copy), output
    B×C_out×H×W channels-last. Same function as the convolution.
    """

    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        if not is_pointwise(conv):
            raise ValueError("GemmConv1x1 needs a 1×1, stride-1, ungrouped, unpadded Conv2d")
        self.register_buffer("weight_t", conv.weight.detach()[:, :, 0, 0].t().contiguous())  # C_in × C_out
        bias = conv.bias.detach().clone() if conv.bias is not None else None
        self.register_buffer("bias", bias)

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        rows = as_rows(x)
        weight = self.weight_t.to(rows.dtype)
        if self.bias is None:
            out = torch.mm(rows, weight)
        else:
            out = torch.addmm(self.bias.to(rows.dtype), rows, weight)
        return from_rows(out, b, h, w)


def is_pointwise(conv: nn.Module) -> bool:
    """True for a plain 1×1 ``nn.Conv2d`` (stride 1, no padding, no dilation, one group)."""
    return (
        type(conv) is nn.Conv2d
        and tuple(conv.kernel_size) == (1, 1)
        and tuple(conv.stride) == (1, 1)
        and tuple(conv.dilation) == (1, 1)
        and conv.groups == 1
        and (conv.padding == "valid" or tuple(conv.padding) == (0, 0))
    )


class ReplicatePadConv(nn.Module):
    """A ``padding_mode="replicate"`` convolution as an explicit replicate pad then an unpadded convolution.

    The pad output is put back into the input's memory format, so the convolution runs on the fast
    channels-last path instead of a plain-layout fallback. Same function as the original convolution.
    """

    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        if conv.padding_mode != "replicate" or isinstance(conv.padding, str):
            raise ValueError("ReplicatePadConv needs a Conv2d with padding_mode='replicate' and numeric padding")
        ph, pw = conv.padding
        self.pads = (pw, pw, ph, ph)
        self.conv = nn.Conv2d(
            conv.in_channels,
            conv.out_channels,
            conv.kernel_size,
            conv.stride,
            0,
            conv.dilation,
            conv.groups,
            bias=conv.bias is not None,
        )
        self.conv.load_state_dict(conv.state_dict())

    def forward(self, x: Tensor) -> Tensor:
        padded = F.pad(x, self.pads, mode="replicate")
        if is_channels_last(x):
            padded = padded.contiguous(memory_format=torch.channels_last)
        return self.conv(padded)


class FastInstanceNorm(nn.Module):
    """(x − mean) / √(var + eps) per sample and channel over H×W (biased variance), keeping x's memory format.

    Same function as ``nn.InstanceNorm2d(affine=False, track_running_stats=False)``. Input/output B×C×H×W.
    For one channels-last image, these are batch-norm statistics over the batch of one: torch's channels-last
    batch norm computes them in one fused pass with float32 accumulation (faster than column reductions).
    Several channels-last images are treated as B×(H·W)×C pixel rows: two passes (mean, then centred square
    mean) of column reductions (faster than ``var_mean`` over the strided spatial axes).
    """

    def __init__(self, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = float(eps)

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        if not x.is_contiguous(memory_format=torch.channels_last) or x.is_contiguous():
            var, mean = torch.var_mean(x, dim=(2, 3), unbiased=False, keepdim=True)
            return (x - mean) * torch.rsqrt(var + self.eps)
        if b == 1 and not torch.is_grad_enabled():
            return F.batch_norm(x, None, None, training=True, eps=self.eps)
        pixels = x.permute(0, 2, 3, 1).reshape(b, h * w, c)  # a view
        centred = pixels - pixels.mean(dim=1, keepdim=True)
        var = torch.mean(centred * centred, dim=1, keepdim=True)
        centred.mul_(torch.rsqrt(var + self.eps))
        return centred.view(b, h, w, c).permute(0, 3, 1, 2)


def onednn_normalize_available() -> bool:
    """Whether this torch build has oneDNN's quantised convolution (``torch.ops.onednn.qconv2d_pointwise``), which
    :class:`OneDNNImageNormalizer` runs."""
    onednn = getattr(torch.ops, "onednn", None)
    return (
        torch.backends.mkldnn.is_available()
        and hasattr(onednn, "qconv2d_pointwise")
        and hasattr(onednn, "qconv_prepack")
    )


def normalize_uint8_onednn(image: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """(image / 255 − mean) / std of a uint8 image as one oneDNN call, written as channels-last bfloat16.

    A depthwise 1×1 convolution over the 3 channels in oneDNN's quantised form: the uint8 pixels (scale 1,
    zero point 0) times an int8 weight of 1 whose per-channel scale is 1 / (255 · std), plus the float32 bias
    −mean / std; oneDNN computes that in float32 and rounds once to bfloat16. Equal to
    :func:`las2.models.las2.normalize_image` with ``dtype=torch.bfloat16`` except where oneDNN's fused
    multiply-add rounds differently from torch's multiply then add, which shows only at values that nearly
    cancel (one bfloat16 step, ~4e-6; one of the 768 channel values with the bf16 model's statistics, none
    with the exact ImageNet ones; tested). It needs no float32 copy of the image.

    Args:
        image: B×3×H×W uint8 RGB (0..255), any memory format (channels-last input is read without a reorder).
        mean, std: 1×3×1×1 per-channel ImageNet statistics (of 0..1 images).
    Returns:
        B×3×H×W bfloat16, channels-last.
    """
    scale = (1.0 / (255.0 * std.float())).view(3)
    shift = (-mean.float() / std.float()).view(3)
    ones = torch.ones(3, 1, 1, 1, dtype=torch.int8)
    stride, padding, dilation = [1, 1], [0, 0], [1, 1]
    weight = torch.ops.onednn.qconv_prepack(ones, scale, 1.0, 0, stride, padding, dilation, 3, None)
    zero_points = torch.zeros(3, dtype=torch.int64)
    return torch.ops.onednn.qconv2d_pointwise(
        image, 1.0, 0, weight, scale, zero_points, shift, stride, padding, dilation, 3, 1.0, 0, torch.bfloat16,
        "none", [], "",
    )  # fmt: skip


class OneDNNImageNormalizer(ImageNormalizer):
    """:class:`las2.models.las2.ImageNormalizer` whose fused uint8 → bfloat16 form is
    :func:`normalize_uint8_onednn` (one pass, no float32 copy). Any other input (float images,
    float32 output, gradients, autocast, another device) takes the normaliser's own forms. Built from a
    normaliser (its settings are kept)."""

    def __init__(self, normalizer: ImageNormalizer) -> None:
        super().__init__()
        self.image_mean.copy_(normalizer.image_mean)
        self.image_std.copy_(normalizer.image_std)
        self.fused = normalizer.fused
        self.output_dtype = normalizer.output_dtype
        self.channels_last = normalizer.channels_last
        self.to(normalizer.image_mean.device)

    def forward(self, image: Tensor) -> Tensor:
        if (
            self.fused
            and image.dtype == torch.uint8
            and self.output_dtype == torch.bfloat16
            and image.device.type == "cpu"
            and image.shape[1] == 3
            and not torch.is_grad_enabled()
            and not torch.is_autocast_enabled("cpu")
        ):
            out = normalize_uint8_onednn(image, self.image_mean, self.image_std)
            return out if self.channels_last else out.contiguous()
        return super().forward(image)
