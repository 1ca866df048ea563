"""An inference-only copy of a trained model, faster on the CPU, same outputs.

>>> fast = las2.deploy.inference.optimize_for_inference(las2.create_model("las2-s", weights=...))
>>> disparity, confidence = fast.infer(left, right)   # same contract as LAS2.infer

:func:`optimize_for_inference` never modifies the model it is given: it deep-copies it, applies the generic
module transforms (:func:`transform_modules`), then lets the architecture swap in its inference components:
``work.use_inference_components(options)``, a method of the architecture class (:class:`las2.models.las2.LAS2`
has one). The copy then runs the model's own, single forward; :class:`InferenceModel` only calls it under
``torch.no_grad``. An architecture without that method gets the generic transforms only (and one
:class:`GenericOptimizationWarning`). The transformations, selected by :class:`InferenceOptions` (each can be
switched off to measure it, see ``benchmarks/cpu_speed.py``):

- ``gemm_blocks``: every FasterNet block becomes a :class:`las2.deploy.blocks.GemmFasterNetBlock` (BN folded,
  bias inside the GEMM, GELU in place, residual inside the GEMM), sharing one scratch
  :class:`las2.deploy.blocks.Workspace` (``reuse_buffers``); blocks whose input is a temporary that
  nothing else reads write their output into it (``inplace_residual``, :func:`mark_input_overwrites`);
- ``onednn_fusion`` (with ``precision="bf16"``, where torch has oneDNN): the FasterNet blocks become
  :class:`las2.deploy.blocks.OneDNNFasterNetBlock` instead (two oneDNN inner products with bias, GELU and
  residual fused), the aggregation's strip attentions :class:`las2.deploy.blocks.OneDNNStripAttention`
  (branch sums and gate inside the convolutions), convolutions followed by ReLU / leaky ReLU become
  :class:`las2.deploy.blocks.ConvAct` (the activation fused into the convolution) and transposed
  convolutions :class:`las2.deploy.blocks.ConvTransposeAct` (one oneDNN deconvolution, with the activation
  that follows it fused); all these primitives, and the remaining convolutions (as ``ConvAct`` without
  activation), keep their weights in oneDNN's blocked layout, made once instead of on every call;
- ``fold_bn``: every remaining BatchNorm is folded into the convolution before it;
- ``fast_norm``: InstanceNorm layers become :class:`las2.deploy.blocks.FastInstanceNorm`;
- ``gemm_1x1``: the remaining 1×1 convolutions become GEMMs (:class:`las2.deploy.blocks.GemmConv1x1`) and
  replicate-padded ones an explicit pad + convolution (:class:`las2.deploy.blocks.ReplicatePadConv`);
- ``phase_deconv`` (fp32, off by default): ×2 transposed convolutions (kernel 4, stride 2, padding 1) with fewer than
  :data:`PHASE_DECONV_MAX_CHANNELS` output channels, such as the 9 upsampling logits of the context heads,
  become :class:`las2.deploy.blocks.PhaseConvTranspose` (one dense 2×2 convolution and an interleave of its
  four output phases: oneDNN's deconvolution is slow for so few output channels). Off by default: its second
  full-resolution temporary lets the heap of a long-running process settle later (``docs/deployment.md``);
- ``channels_last``: weights and activations in ``torch.channels_last`` memory format;
- ``fast_correlation`` / ``fast_upsample`` (S/M/L components): the cost volume
  (:class:`las2.models.cost_volume.Correlation`) and the final softmax + context upsampling (the
  ``"upsample"`` slot of :mod:`las2.models.upsampling`) use their fast variants;
- ``batch_views`` (S/M/L only, off by default): one feature-net pass on both views as a batch;
- ``graph_ops`` (off by default, on for ONNX export): loop-free regression, softmaxes and upsampling components;
- ``fast_h`` (H only, with ``channels_last``): H's CPU-inference components
  (:meth:`las2.models.las2_h.LAS2H.use_inference_components`: per-pixel group-wise volume, fused conv +
  activation, merged GRU gates, reused concatenation buffers), swapped into the copy; H runs its own forward;
- ``precision="bf16"``: a weight transform: every weight and buffer is cast to bfloat16 once and the network
  runs in bfloat16 (oneDNN's AMX / AVX-512-BF16 kernels on CPUs that have them), except the input
  normalisation, the soft-argmax, the confidence and the context upsampling, which stay float32; see
  :mod:`las2.deploy.precision` for the supported precisions and their measured accuracy.

In fp32 the result reproduces the original model to float rounding (≤ 1e-3 px is tested on the reference
vectors).
It is for inference only: no training-mode outputs, no gradients.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Any

import torch
from torch import Tensor, nn

from las2.deploy import h_fast  # noqa: F401  (registers LAS2-H's fused update block, a part slot of las2.models.parts)
from las2.deploy.blocks import (
    ConvAct,
    ConvTransposeAct,
    FastInstanceNorm,
    GemmConv1x1,
    OneDNNImageNormalizer,
    PhaseConvTranspose,
    ReplicatePadConv,
    Workspace,
    is_phase_decomposable,
    is_pointwise,
    onednn_fusion_available,
    onednn_normalize_available,
)
from las2.deploy.fuse import count_batchnorms, fold_batchnorm
from las2.errors import InputError
from las2.models.las2 import ImageNormalizer
from las2.models.parts import build_part


@dataclass(frozen=True)
class InferenceOptions:
    """Which inference transformations to apply (all on by default; see the module docstring)."""

    fold_bn: bool = True
    gemm_blocks: bool = True
    fast_norm: bool = True
    channels_last: bool = True
    fast_correlation: str | None = "band"  # "band", "inplace", "gather" (exportable) or None (the model's own)
    fast_upsample: bool = True
    graph_ops: bool = False  # export-friendly regression/softmax/upsampling (no Python loops, explicit softmax)
    batch_views: bool = False  # S/M/L: run the feature net once on both views stacked as a batch of 2B
    reuse_buffers: bool = True  # GEMM blocks write their temporaries into one reused workspace
    inplace_residual: bool = True  # GEMM blocks whose input is a temporary write their residual sum into it
    gemm_1x1: bool = True  # remaining 1×1 convolutions as GEMMs; replicate-padded convs with an explicit pad
    phase_deconv: bool = False  # fp32, opt-in: ×2 transposed convs with few outputs as a 2×2 conv + interleave
    fast_h: bool = True  # LAS2-H: its CPU-inference components (LAS2H.use_inference_components)
    precision: str = "fp32"  # "fp32" or "bf16" (weights and activations; see las2.deploy.precision)
    onednn_fusion: bool = True  # bf16: oneDNN fused epilogues (FasterNet blocks, strip attention, conv + act)

    def describe(self) -> str:
        """Short text listing the enabled options (for benchmark tables)."""
        on = [k if v is True else f"{k}={v}" for k, v in asdict(self).items() if v]
        return ", ".join(on) if on else "none"


FAST_CORRELATIONS = ("band", "inplace", "gather")  # las2.models.cost_volume.Correlation methods

PHASE_DECONV_MAX_CHANNELS = 16
"""``phase_deconv`` rewrites transposed convolutions with fewer output channels than this; at 16 and more,
oneDNN's own deconvolution is as fast as the 2×2 convolution plus its interleave."""


class GenericOptimizationWarning(UserWarning):
    """The model's architecture defines no ``use_inference_components``: only the generic transforms apply."""


def _replace_modules(model: nn.Module, predicate: Any, build: Any) -> int:
    """Replace every submodule m with ``predicate(m)`` true by ``build(m)``; returns the number replaced."""
    count = 0
    for parent in list(model.modules()):
        for name, child in list(parent._modules.items()):
            if child is not None and predicate(child):
                parent._modules[name] = build(child)
                count += 1
    return count


def block_parts(options: InferenceOptions) -> dict[str, str]:
    """The implementations :func:`optimize_for_inference` fills the ``"fasternet_block"`` and
    ``"strip_attention"`` part slots (:mod:`las2.models.parts`) with, for ``options``: ``onednn`` forms with
    ``onednn_fusion`` in bf16 where oneDNN runs them, ``gemm`` blocks with ``gemm_blocks``, else ``reference``."""
    onednn = _uses_onednn_fusion(options)
    if not options.gemm_blocks:
        block = "reference"
    else:
        block = "onednn" if onednn else "gemm"
    return {"fasternet_block": block, "strip_attention": "onednn" if onednn else "reference"}


def _is_fasternet_block(module: nn.Module) -> bool:
    from las2.models.layers import FasterNetBlock

    return isinstance(module, FasterNetBlock)


def _is_strip_attention(module: nn.Module) -> bool:
    from las2.models.aggregation import StripAttention

    return isinstance(module, StripAttention)


def _is_plain_instance_norm(module: nn.Module) -> bool:
    return isinstance(module, nn.InstanceNorm2d) and not module.affine and not module.track_running_stats


def _uses_onednn_fusion(options: InferenceOptions) -> bool:
    return options.onednn_fusion and options.precision == "bf16" and onednn_fusion_available()


def _is_zero_padded(conv: nn.Module) -> bool:
    return conv.padding_mode == "zeros" and not isinstance(conv.padding, str)


def _fuse_following_activations(model: nn.Module, conv_type: type, build: Any, alone: bool) -> int:
    """In every ``nn.Sequential`` of ``model``, each zero-padded ``conv_type`` module followed (after any
    ``nn.Identity``, such as a folded BatchNorm) by ReLU or leaky ReLU becomes ``build(conv, act, slope)`` and
    the activation ``nn.Identity``; with ``alone`` one without such an activation becomes
    ``build(conv, "none", 0.01)``. Returns the number replaced."""
    count = 0
    for module in list(model.modules()):
        if not isinstance(module, nn.Sequential):
            continue
        names = list(module._modules)
        for index, name in enumerate(names):
            conv = module._modules[name]
            if type(conv) is not conv_type or not _is_zero_padded(conv):
                continue
            after = index + 1
            while after < len(names) and isinstance(module._modules[names[after]], nn.Identity):
                after += 1
            act = module._modules[names[after]] if after < len(names) else None
            if isinstance(act, nn.LeakyReLU):
                kind, slope = "leaky_relu", act.negative_slope
            elif isinstance(act, nn.ReLU):
                kind, slope = "relu", 0.01
            elif alone:
                kind, slope = "none", 0.01
            else:
                continue
            module._modules[name] = build(conv, kind, slope)
            if kind != "none":
                module._modules[names[after]] = nn.Identity()
            count += 1
    return count


def fuse_conv_activations(model: nn.Module) -> int:
    """In every ``nn.Sequential`` of ``model``, a zero-padded ``nn.Conv2d`` followed (after any ``nn.Identity``,
    such as a folded BatchNorm) by ReLU or leaky ReLU becomes one :class:`ConvAct`; the activation becomes
    ``nn.Identity``. In place; returns the number fused. Same function (the activation runs in the
    convolution's epilogue)."""
    return _fuse_following_activations(
        model, nn.Conv2d, lambda conv, act, slope: ConvAct(conv, act, negative_slope=slope), alone=False
    )


def fuse_transposed_convs(model: nn.Module) -> int:
    """Every zero-padded ``nn.ConvTranspose2d`` of ``model`` becomes a :class:`ConvTransposeAct`: in an
    ``nn.Sequential`` with the ReLU or leaky ReLU that follows it (after any ``nn.Identity``, such as a folded
    BatchNorm; that activation becomes ``nn.Identity``), elsewhere alone (``act="none"``). In place; returns
    the number replaced. Same function."""
    fused = _fuse_following_activations(model, nn.ConvTranspose2d, ConvTransposeAct, alone=True)
    return fused + _replace_modules(
        model, lambda m: type(m) is nn.ConvTranspose2d and _is_zero_padded(m), ConvTransposeAct
    )


def pack_convolutions(model: nn.Module) -> int:
    """Every remaining zero-padded ``nn.Conv2d`` of ``model`` becomes a :class:`ConvAct` without activation,
    whose weight is blocked for oneDNN once instead of on every call (and then kept only in that layout).
    In place; returns the number replaced. Same function."""
    return _replace_modules(model, lambda m: type(m) is nn.Conv2d and _is_zero_padded(m), ConvAct)


def mark_input_overwrites(model: nn.Module) -> int:
    """Let every :class:`las2.deploy.blocks.GemmFasterNetBlock` of ``model`` whose input is provably a
    temporary that nothing reads after it write its output into that input (``overwrite_input``). In place;
    returns the number marked.

    A block's input is such a temporary when the container that calls it made it just before and drops it
    (the structure of the container's forward, not the data, decides):

    - in an ``nn.Sequential``, the output of the module before it when that module is a FasterNet block or
      an aggregation block (:class:`las2.models.layers.FasterNetResidual`), which return a tensor of their
      own (or one they took over the same way);
    - in a ``FasterNetResidual`` with a projection, the projection's output (``block(proj(x))``);
    - in a backbone stage (:class:`las2.models.backbone.FasterNetStage`) with a downsampling layer, the first
      block's input (``blocks(downsample(x))``).

    A block reached any other way (first in its ``nn.Sequential``, after an identity, or called directly)
    keeps writing a new output, so callers that still read their tensor are never affected.
    """
    from las2.deploy.blocks import GemmFasterNetBlock
    from las2.models.backbone import FasterNetStage
    from las2.models.layers import FasterNetBlock, FasterNetResidual

    owners = (GemmFasterNetBlock, FasterNetBlock, FasterNetResidual)
    marked: set[int] = set()

    def mark(module: nn.Module) -> None:
        if isinstance(module, FasterNetResidual) and isinstance(module.proj, nn.Identity):
            module = module.block  # block(x): the block's input is the residual module's input
        if isinstance(module, GemmFasterNetBlock):
            module.overwrite_input = True
            marked.add(id(module))

    for module in model.modules():
        if isinstance(module, nn.Sequential):
            children = list(module)
            for before, child in zip(children, children[1:], strict=False):
                if isinstance(before, owners):
                    mark(child)
        elif isinstance(module, FasterNetResidual) and not isinstance(module.proj, nn.Identity):
            mark(module.block)
        elif isinstance(module, FasterNetStage) and not isinstance(module.downsample, nn.Identity):
            mark(module.blocks[0])
    return len(marked)


def transform_modules(model: nn.Module, options: InferenceOptions) -> dict[str, int]:
    """Apply the module-level options to ``model`` in place (call on a copy). Returns counts per change."""
    names = ("gemm_blocks", "onednn_blocks", "inplace_blocks", "folded_bn", "instance_norms", "gemm_1x1")
    counts = dict.fromkeys((*names, "replicate_pad_convs", "phase_deconvs"), 0)
    block = block_parts(options)["fasternet_block"]
    if block != "reference":
        arguments = {"workspace": Workspace() if options.reuse_buffers else None} if block == "gemm" else {}
        counts[f"{block}_blocks"] = _replace_modules(
            model, _is_fasternet_block, lambda module: build_part("fasternet_block", block, module, **arguments)
        )
        if block == "gemm" and options.inplace_residual:
            counts["inplace_blocks"] = mark_input_overwrites(model)
    if options.fold_bn:
        counts["folded_bn"] = fold_batchnorm(model)
    if options.fast_norm:
        counts["instance_norms"] = _replace_modules(model, _is_plain_instance_norm, lambda m: FastInstanceNorm(m.eps))
    if options.gemm_1x1:
        counts["gemm_1x1"] = _replace_modules(model, is_pointwise, GemmConv1x1)
        counts["replicate_pad_convs"] = _replace_modules(
            model,
            lambda m: type(m) is nn.Conv2d and m.padding_mode == "replicate" and not isinstance(m.padding, str),
            ReplicatePadConv,
        )
    if options.phase_deconv and options.precision == "fp32":
        counts["phase_deconvs"] = _replace_modules(
            model,
            lambda m: is_phase_decomposable(m) and m.out_channels < PHASE_DECONV_MAX_CHANNELS,
            PhaseConvTranspose,
        )
    for p in model.parameters():
        p.requires_grad_(False)
    if options.channels_last:
        model.to(memory_format=torch.channels_last)
    if options.precision == "bf16":
        model.to(torch.bfloat16)
        normalize = getattr(model, "normalize", None)
        if normalize is not None:
            normalize.float()  # images are normalised in float32, then cast (LAS2: its normalize component)
    return counts


class InferenceModel(nn.Module):
    """Inference wrapper around a transformed copy of a model (any architecture).

    ``forward(left, right, test_mode=True, **kw)`` → ``model(left, right, test_mode=True, **kw)`` and
    ``infer(left, right, **kw)`` → ``model.infer(left, right, **kw)``, under ``torch.no_grad``: the wrapped
    model's own forward, with the components :func:`optimize_for_inference` swapped in. Inputs: B×3×H×W RGB
    0..255, float (LAS2 also takes uint8; for LAS2 H and W multiples of 32). A model with
    ``use_inference_components`` takes these inputs as they are (its components cast and lay out the image);
    for the others the inputs are cast to the compute dtype and memory format first.
    """

    def __init__(self, model: nn.Module, options: InferenceOptions, counts: dict[str, int]) -> None:
        super().__init__()
        self.model = model
        self.options = options
        self.counts = counts
        self.has_components = callable(getattr(model, "use_inference_components", None))

    @property
    def config(self) -> Any:
        return getattr(self.model, "config", None)

    @property
    def compute_dtype(self) -> torch.dtype:
        """The dtype the network runs in (float32, or bfloat16 for ``precision="bf16"``)."""
        return torch.bfloat16 if self.options.precision == "bf16" else torch.float32

    def _prepare(self, image: Tensor) -> Tensor:
        """The input as a model without inference components runs it (compute dtype, memory format)."""
        if self.has_components or not isinstance(image, Tensor):
            return image  # the model's components prepare it / the model reports the bad input
        if self.options.precision == "bf16" and image.dtype != torch.bfloat16:
            image = image.to(torch.bfloat16)
        if self.options.channels_last:
            return image.contiguous(memory_format=torch.channels_last)
        return image

    def forward(
        self, left: Tensor, right: Tensor, test_mode: bool = True, iters: int | None = None, **kwargs: Any
    ) -> Tensor:
        """B×1×H×W disparity (px) of the wrapped model's test mode; ``iters`` is for iterative models."""
        if not test_mode:
            raise ValueError("an inference model only has the test-mode output (use the original model to train)")
        with torch.no_grad():
            if iters is not None:
                kwargs["iters"] = _check_iterative(self.model, iters)
            return self.model(self._prepare(left), self._prepare(right), test_mode=True, **kwargs)

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor, iters: int | None = None, **kwargs: Any) -> tuple[Tensor, Tensor]:
        """(disparity B×1×H×W px, confidence B×1×H×W in [0, 1]) as the wrapped model's ``infer``."""
        infer = getattr(self.model, "infer", None)
        if infer is None:
            raise TypeError(f"{type(self.model).__name__} has no infer(left, right) → (disparity, confidence)")
        if iters is not None:
            kwargs["iters"] = _check_iterative(self.model, iters)
        return infer(self._prepare(left), self._prepare(right), **kwargs)


def _check_iterative(model: nn.Module, iters: int) -> int:
    """``iters`` for an iterative model, else ValueError (feed-forward models have no iterations)."""
    from las2.models.records import is_iterative

    if not is_iterative(model):
        raise ValueError(f"iters applies to iterative models only ({type(model).__name__} is feed-forward)")
    return iters


EXPORT_OPTIONS = InferenceOptions(
    fold_bn=True,
    gemm_blocks=False,
    fast_norm=False,
    gemm_1x1=False,
    channels_last=False,
    fast_correlation="gather",
    fast_upsample=False,
    graph_ops=True,
    reuse_buffers=False,
)
"""Options of the graph that :func:`las2.deploy.onnx.export_onnx` exports for S/M/L: the one model with BatchNorm
folded, plain convolutions (runtimes fuse and lay them out themselves) and its export components: the MatMul +
Gather cost volume and explicit channel softmaxes instead of a 48-step loop and Softmax on a non-last axis."""


COMPILE_OPTIONS = InferenceOptions(gemm_blocks=False, reuse_buffers=False, fast_h=False, onednn_fusion=False)
"""Options of a copy that ``torch.compile`` will compile: the fast path without the GEMM blocks, whose reused
workspace and in-place GELU are eager-mode tricks that the compiler cannot fuse, without the oneDNN fused blocks
of bf16 (dynamo cannot trace ``torch.ops.mkldnn._linear_pointwise``), and without LAS2-H's CPU components (their
fused oneDNN convolutions fail the compiled graph's stride checks). Inductor fuses the plain blocks' elementwise
work itself. In bf16 the eager oneDNN fused blocks (the default) are faster than a compiled copy
(``python benchmarks/cpu_speed.py --variants optimized_bf16 bf16_no_onednn_fusion compiled_bf16``)."""


def optimize_for_inference(
    model: nn.Module,
    options: InferenceOptions | None = None,
    inplace: bool = False,
    for_compile: bool = False,
    **overrides: Any,
) -> InferenceModel:
    """A faster inference copy of ``model``.

    Args:
        model: a stereo model with trained weights: LAS2-S/M/L/H, or any architecture with the
            ``forward(left, right, test_mode=True)`` contract (it gets the generic transforms, and its
            ``use_inference_components(options)`` if it defines one).
        options: which transformations to apply (default: all, or :data:`COMPILE_OPTIONS` with
            ``for_compile``); keyword ``overrides`` replace single fields, e.g.
            ``optimize_for_inference(m, channels_last=False)``.
        inplace: transform ``model`` itself instead of a deep copy (saves the copy's memory; ``model`` must
            not be used for training or through its own forward afterwards).
        for_compile: the copy will be compiled with ``torch.compile``: without ``options``, use
            :data:`COMPILE_OPTIONS` instead of the defaults.
    Returns:
        :class:`InferenceModel` in eval mode on the model's device.
    """
    default = COMPILE_OPTIONS if for_compile else InferenceOptions()
    options = replace(options or default, **overrides)
    from las2.deploy.precision import check_precision

    options = replace(options, precision=check_precision(options.precision))
    if options.precision == "fp16":
        raise InputError("the optimised copy runs in fp32 or bf16; fp16 is float16 autocast around the plain model")
    if options.fast_correlation not in (None, *FAST_CORRELATIONS):
        raise ValueError(f"fast_correlation must be one of {list(FAST_CORRELATIONS)} or None")
    work = (model if inplace else copy.deepcopy(model)).eval()
    counts = transform_modules(work, options)
    counts["batchnorms_left"] = count_batchnorms(work)
    use_components = getattr(work, "use_inference_components", None)
    if callable(use_components):
        use_components(options)
    else:
        warnings.warn(
            f"{type(work).__name__} defines no use_inference_components(options): optimizing it applies only the "
            "generic module transforms (BatchNorm folding, GEMM blocks, 1×1 GEMMs, channels-last, weight cast)",
            GenericOptimizationWarning,
            stacklevel=2,
        )
    # After the architecture's components (LAS2-H builds its own fused convolutions from its layers) and the
    # layout and dtype changes (the fused convolutions block their weights themselves, on their first call).
    counts["conv_activations"] = counts["strip_attentions"] = counts["transposed_convs"] = 0
    counts["packed_convs"] = counts["onednn_normalizers"] = 0
    if _uses_onednn_fusion(options):
        counts["conv_activations"] = fuse_conv_activations(work)
        counts["transposed_convs"] = fuse_transposed_convs(work)
        counts["strip_attentions"] = _replace_modules(
            work, _is_strip_attention, partial(build_part, "strip_attention", block_parts(options)["strip_attention"])
        )
        counts["packed_convs"] = pack_convolutions(work)  # after the blocks and attentions that hold convolutions
        if onednn_normalize_available():  # after the components, which set the normaliser's output form
            counts["onednn_normalizers"] = _replace_modules(
                work, lambda m: type(m) is ImageNormalizer, OneDNNImageNormalizer
            )
    return InferenceModel(work, options, counts).eval()
