"""An inference-only copy of a trained LAS2 model, faster on the CPU, same outputs.

>>> fast = las2.deploy.inference.optimize_for_inference(las2.create_model("las2-s", weights=...))
>>> disparity, confidence = fast.infer(left, right)   # same contract as LAS2.infer

:func:`optimize_for_inference` never modifies the model it is given: it deep-copies it, then applies the
transformations selected by :class:`InferenceOptions` (each can be switched off to measure it, see
``benchmarks/cpu_speed.py``):

- ``gemm_blocks``: every FasterNet block becomes a :class:`las2.deploy.blocks.GemmFasterNetBlock` (BN folded,
  bias inside the GEMM, GELU in place, residual inside the GEMM), sharing one scratch
  :class:`las2.deploy.blocks.Workspace` (``reuse_buffers``);
- ``fold_bn``: every remaining BatchNorm is folded into the convolution before it;
- ``fast_norm``: InstanceNorm layers become :class:`las2.deploy.blocks.FastInstanceNorm`;
- ``gemm_1x1``: the remaining 1×1 convolutions become GEMMs (:class:`las2.deploy.blocks.GemmConv1x1`) and
  replicate-padded ones an explicit pad + convolution (:class:`las2.deploy.blocks.ReplicatePadConv`);
- ``channels_last``: weights and activations in ``torch.channels_last`` memory format;
- ``fast_correlation`` / ``fast_upsample`` (S/M/L only): the cost volume and the final softmax + context
  upsampling use :mod:`las2.deploy.fast_ops`;
- ``batch_views`` (S/M/L only, off by default): one feature-net pass on both views as a batch;
- ``graph_ops`` (off by default, on for ONNX export): loop-free regression, softmaxes and upsampling;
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
from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
from torch import Tensor, nn

from las2.deploy.blocks import (
    FastInstanceNorm,
    GemmConv1x1,
    GemmFasterNetBlock,
    ReplicatePadConv,
    Workspace,
    is_pointwise,
)
from las2.deploy.fast_ops import (
    correlation_band,
    correlation_gather,
    correlation_inplace,
    graph_context_upsample,
    graph_disparity_regression,
    normalize_image,
    softmax_context_upsample,
)
from las2.deploy.fuse import count_batchnorms, fold_batchnorm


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
    gemm_1x1: bool = True  # remaining 1×1 convolutions as GEMMs; replicate-padded convs with an explicit pad
    fast_h: bool = True  # LAS2-H: its CPU-inference components (LAS2H.use_inference_components)
    precision: str = "fp32"  # "fp32" or "bf16" (weights and activations; see las2.deploy.precision)

    def describe(self) -> str:
        """Short text listing the enabled options (for benchmark tables)."""
        on = [k if v is True else f"{k}={v}" for k, v in asdict(self).items() if v]
        return ", ".join(on) if on else "none"


_CORRELATIONS = {"band": correlation_band, "inplace": correlation_inplace, "gather": correlation_gather}


def _replace_modules(model: nn.Module, predicate: Any, build: Any) -> int:
    """Replace every submodule m with ``predicate(m)`` true by ``build(m)``; returns the number replaced."""
    count = 0
    for parent in list(model.modules()):
        for name, child in list(parent._modules.items()):
            if child is not None and predicate(child):
                parent._modules[name] = build(child)
                count += 1
    return count


def _is_fasternet_block(module: nn.Module) -> bool:
    from las2.models.layers import FasterNetBlock

    return isinstance(module, FasterNetBlock)


def _is_plain_instance_norm(module: nn.Module) -> bool:
    return isinstance(module, nn.InstanceNorm2d) and not module.affine and not module.track_running_stats


def transform_modules(model: nn.Module, options: InferenceOptions) -> dict[str, int]:
    """Apply the module-level options to ``model`` in place (call on a copy). Returns counts per change."""
    counts = {"gemm_blocks": 0, "folded_bn": 0, "instance_norms": 0, "gemm_1x1": 0, "replicate_pad_convs": 0}
    if options.gemm_blocks:
        workspace = Workspace() if options.reuse_buffers else None
        counts["gemm_blocks"] = _replace_modules(
            model, _is_fasternet_block, lambda block: GemmFasterNetBlock(block, workspace)
        )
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
    for p in model.parameters():
        p.requires_grad_(False)
    if options.channels_last:
        model.to(memory_format=torch.channels_last)
    if options.precision == "bf16":
        model.to(torch.bfloat16)
        normalize = getattr(model, "normalize", None)
        if normalize is not None:
            normalize.float()  # images are normalised in float32, then cast (see InferenceModel._prepare)
    return counts


class InferenceModel(nn.Module):
    """Inference wrapper around a transformed copy of a LAS2 model (S, M, L or H).

    ``forward(left, right, test_mode=True, **kw)`` → B×1×H×W disparity (px); ``infer(left, right, **kw)`` →
    (disparity, confidence), both as the wrapped model defines them. Inputs: B×3×H×W RGB 0..255 float, H and W
    multiples of 32. For S/M/L the test-mode pass is re-implemented here so that the fast cost volume and
    upsampling can be used; H runs its own forward on the transformed modules.
    """

    def __init__(self, model: nn.Module, options: InferenceOptions, counts: dict[str, int]) -> None:
        super().__init__()
        self.model = model
        self.options = options
        self.counts = counts
        from las2.models.las2 import LAS2

        self.feed_forward = isinstance(model, LAS2)

    @property
    def config(self) -> Any:
        return getattr(self.model, "config", None)

    @property
    def compute_dtype(self) -> torch.dtype:
        """The dtype the network runs in (float32, or bfloat16 for ``precision="bf16"``)."""
        return torch.bfloat16 if self.options.precision == "bf16" else torch.float32

    def _prepare(self, image: Tensor) -> Tensor:
        if self.options.precision == "bf16" and image.dtype != torch.bfloat16:
            image = image.to(torch.bfloat16)
        if self.options.channels_last:
            return image.contiguous(memory_format=torch.channels_last)
        return image

    def _normalized(self, image: Tensor) -> Tensor:
        """The normalised image in the compute dtype and memory format (one pass; graphs keep the module)."""
        norm = self.model.normalize
        if self.options.graph_ops:
            return self._prepare(norm(image))
        return normalize_image(image, norm.image_mean, norm.image_std, self.compute_dtype, self.options.channels_last)

    def _feed_forward(self, left: Tensor, right: Tensor, confidence: bool = False) -> tuple[Tensor, Tensor | None]:
        """S/M/L test pass → (full-res disparity B×1×H×W px, full-res confidence B×1×H×W or None); the inputs
        were checked by :meth:`forward` / :meth:`infer`."""
        from las2.models.confidence import confidence_map
        from las2.models.cost_volume import correlation_volume
        from las2.models.upsampling import context_upsample, disparity_regression

        m = self.model
        opts = self.options
        left_n = self._normalized(left)
        if opts.batch_views:
            b = left.shape[0]
            both = m.fnet(torch.cat([left_n, self._normalized(right)], dim=0))
            feats_l = [f[:b] for f in both]
            right_p2 = both[0][b:]
            del both
        else:
            # Only p2 of the right view is needed: its other levels and normalized image are dropped early.
            right_p2 = m.fnet(self._normalized(right))[0]
            feats_l = m.fnet(left_n)
        correlation = _CORRELATIONS.get(opts.fast_correlation or "", correlation_volume)
        cost = correlation(feats_l[0], right_p2, m.num_disp)
        del right_p2
        cost = self._prepare(cost) if opts.channels_last else cost.contiguous()
        logits = m.cost_agg(cost, feats_l)
        del cost
        if opts.graph_ops:
            disp, prob = graph_disparity_regression(logits.float())
        else:
            disp, prob = disparity_regression(logits.float().contiguous())
        del logits
        conf = confidence_map(prob, disp, left.shape[-2:]) if confidence else None
        del prob
        weights_logits = m.refine_3(m.refine_2(m.refine_1(feats_l[0]), m.stem_2(left_n)))
        del feats_l, left_n
        if opts.graph_ops:
            disp_up = graph_context_upsample(disp * 4.0, weights_logits)
        elif opts.fast_upsample:
            disp_up = softmax_context_upsample(disp * 4.0, weights_logits)
        else:
            disp_up = context_upsample(disp * 4.0, torch.softmax(weights_logits, dim=1).float())
        return disp_up, conf

    def forward(
        self, left: Tensor, right: Tensor, test_mode: bool = True, iters: int | None = None, **kwargs: Any
    ) -> Tensor:
        """B×1×H×W disparity (px) of the wrapped model's test mode; ``iters`` is for LAS2-H only."""
        if not test_mode:
            raise ValueError("an inference model only has the test-mode output (use the original model to train)")
        from las2.models.las2 import check_input_size

        check_input_size(left, right)
        with torch.no_grad():
            if self.feed_forward:
                if iters is not None or kwargs:
                    raise ValueError(f"unsupported arguments for a feed-forward model: {['iters', *kwargs]}")
                return self._feed_forward(left, right)[0]
            if iters is not None:
                kwargs["iters"] = iters
            return self.model(left, right, test_mode=True, **kwargs)

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor, iters: int | None = None) -> tuple[Tensor, Tensor]:
        """(disparity B×1×H×W px, confidence B×1×H×W in [0, 1]) as the wrapped model's ``infer``."""
        from las2.models.las2 import check_input_size

        check_input_size(left, right)
        if not self.feed_forward:
            kwargs = {} if iters is None else {"iters": iters}
            return self.model.infer(left, right, **kwargs)
        if iters is not None:
            raise ValueError("iters applies to LAS2-H only")
        return self._feed_forward(left, right, confidence=True)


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
"""Options of the graph that :func:`las2.deploy.onnx.export_onnx` exports for S/M/L: BatchNorm folded, plain
convolutions (runtimes fuse and lay them out themselves), the MatMul + Gather cost volume and explicit channel
softmaxes instead of a 48-step loop and Softmax on a non-last axis."""


def optimize_for_inference(
    model: nn.Module, options: InferenceOptions | None = None, inplace: bool = False, **overrides: Any
) -> InferenceModel:
    """A faster inference copy of ``model``.

    Args:
        model: a LAS2 model (S/M/L/H) with trained weights.
        options: which transformations to apply (default: all); keyword ``overrides`` replace single fields,
            e.g. ``optimize_for_inference(m, channels_last=False)``.
        inplace: transform ``model`` itself instead of a deep copy (saves the copy's memory; ``model`` must
            not be used for training or through its own forward afterwards).
    Returns:
        :class:`InferenceModel` in eval mode on the model's device.
    """
    options = replace(options or InferenceOptions(), **overrides)
    from las2.deploy.precision import check_precision

    options = replace(options, precision=check_precision(options.precision))
    if options.fast_correlation not in (None, *_CORRELATIONS):
        raise ValueError(f"fast_correlation must be one of {sorted(_CORRELATIONS)} or None")
    work = (model if inplace else copy.deepcopy(model)).eval()
    counts = transform_modules(work, options)
    if hasattr(work, "use_inference_components"):
        work.use_inference_components(options)
    counts["batchnorms_left"] = count_batchnorms(work)
    return InferenceModel(work, options, counts).eval()
