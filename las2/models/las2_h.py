"""LAS2-H: the iterative Lite Any Stereo V2 model (M's encoder and aggregation plus a selective-GRU tail).

Pipeline: normalize → FeatureNet on each view → group-wise correlation Gv (8 groups, 48 hypotheses at 1/4) →
aggregation of its group mean → soft-argmax init δ0 → ``iters`` GRU steps that sample the geometry / all-pairs
pyramids around δ and add a residual Δ → learned ×4 upsampling with weights from the GRU's mask feature and an
InstanceNorm image stem.

One forward (:meth:`LAS2H._run`) over swappable components; the CPU-inference and export variants are swapped in
by :meth:`LAS2H.use_inference_components` (see :mod:`las2.models.lookup`, :mod:`las2.models.update`,
:mod:`las2.deploy.h_fast`).
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.errors import InputError
from las2.models.aggregation import CostAggregation, use_training_strips
from las2.models.confidence import confidence_map
from las2.models.las2 import MAX_DISPARITY, ImageNormalizer, check_input_size
from las2.models.layers import ConvNormAct, instance_norm
from las2.models.lookup import GatherEncoding, GridSampleEncoding, PixelRowEncoding, column_index
from las2.models.neck import FeatureNet
from las2.models.parts import build_part, register_part
from las2.models.records import ModelRecord, register
from las2.models.update import ChannelAttention, ContextNet, MergedGateUpdateBlock, SpatialAttention, UpdateBlock
from las2.models.upsampling import (
    disparity_regression,
    softmax_upsample,
)


@dataclass(frozen=True)
class LAS2HConfig:
    """Hyper-parameters of LAS2-H (the released model uses these defaults)."""

    name: str = "las2-h"
    blocks: tuple[int, int, int] = (4, 8, 16)
    mlp_ratio: float = 4.0
    max_disp: int = MAX_DISPARITY
    iters: int = 4
    levels: int = 2
    radius: int = 4
    groups: int = 8
    hidden_dim: int = 64


LAS2_H = LAS2HConfig()


def check_iters(iters: object) -> int:
    """Return ``iters`` as an int; raise :class:`~las2.errors.InputError` (a ValueError) unless it is an integer ≥ 1.

    Numpy integers are accepted; bools, floats and strings are not.
    """
    try:
        value = operator.index(iters) if not isinstance(iters, bool) else None
    except TypeError:
        value = None
    if value is None or value < 1:
        raise InputError(f"iters must be an integer >= 1 (number of GRU refinement steps), got {iters!r}")
    return value


class GuidedUpsample(nn.Module):
    """``spx_2_gru``: fuse the GRU mask feature μ (B×16×h×w) with the image stem s2 (B×16×2h×2w).

    u = LReLU0.01(ConvT4/2/1(μ)) at 1/2; v = LReLU0.01(Conv3×3(cat[u, s2])) (upsampled first) → B×32×2h×2w.
    """

    def __init__(self, mask_ch: int = 16, stem_ch: int = 16) -> None:
        super().__init__()
        self.conv1 = ConvNormAct(nn.ConvTranspose2d(mask_ch, mask_ch, 4, 2, 1, bias=False), None, nn.LeakyReLU(0.01))
        self.conv2 = ConvNormAct(
            nn.Conv2d(mask_ch + stem_ch, 2 * stem_ch, 3, 1, 1, bias=False), None, nn.LeakyReLU(0.01)
        )

    def forward(self, mask: Tensor, stem: Tensor) -> Tensor:
        u = self.conv1(mask)
        if u.shape[-2:] != stem.shape[-2:]:
            u = F.interpolate(u, size=stem.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv2(torch.cat([u, stem], dim=1))


def build_stem() -> nn.Sequential:
    """H's ``stem_2``: normalized image B×3×H×W → B×16×H/2×W/2 (two convs with InstanceNorm, no norm keys)."""
    return nn.Sequential(
        ConvNormAct(nn.Conv2d(3, 16, 3, 2, 1, bias=False), instance_norm(16), nn.LeakyReLU(0.01)),
        ConvNormAct(nn.Conv2d(16, 16, 3, 1, 1, bias=False), instance_norm(16), nn.ReLU()),
    )


register_part("h_lookup_encoding", "reference")(GridSampleEncoding)
register_part("h_lookup_encoding", "gather")(GatherEncoding)
register_part("h_lookup_encoding", "pixel_row")(PixelRowEncoding)
register_part("h_update_block", "reference")(lambda block: block)
register_part("h_update_block", "merged_gates")(MergedGateUpdateBlock)

H_CPU_INFERENCE_PARTS = {
    "h_lookup_encoding": "pixel_row",
    "regression": "pixel_row",
    "upsample": "banded",
    "h_update_block": "fused",  # registered by las2.deploy.h_fast
}
"""LAS2-H's parts for CPU inference (``fast_h`` with ``channels_last``)."""
H_EXPORT_PARTS = {
    "h_lookup_encoding": "gather",
    "regression": "graph",
    "upsample": "graph",
    "h_update_block": "merged_gates",
}
"""LAS2-H's parts for export (``graph_ops``): GatherElements instead of GridSample, explicit softmax, no loops."""


@dataclass
class _Pass:
    """Intermediate results of one forward pass (quarter resolution unless stated)."""

    predictions: list[Tensor]  # full-res upsampled disparities, oldest first
    init_disp: Tensor  # B×1×h×w soft-argmax of the aggregated volume
    prob: Tensor | None  # B×D×h×w its softmax (kept only when asked: the confidence)
    disp: Tensor  # B×1×h×w after the last iteration
    feats_l: list[Tensor] | None  # kept only when asked (kd_mode)
    feats_r: list[Tensor] | None


class LAS2H(nn.Module):
    """LAS2-H, the iterative variant.

    Inputs to :meth:`forward`: ``left``, ``right`` B×3×H×W RGB in 0..255 (float or uint8; H, W multiples of 32).
    Outputs (disparities in full-resolution pixels, left view):

    - ``test_mode=True``: B×1×H×W upsampled disparity after the last iteration (only that one is upsampled).
    - default: ``[up(iter N), …, up(iter 1), init_bilinear]`` (iters + 1 tensors, index 0 = final).
    - ``kd_mode=True``: ``(that list, features_left, features_right)``; ``test_mode`` takes precedence.

    ``iters`` (default ``config.iters`` = 4) must be ≥ 1: unlike the official code, which returns None for
    ``iters=0`` in test mode, this raises :class:`~las2.errors.InputError` (a ValueError).

    ``frozen_modules`` names top-level children kept in eval mode by :meth:`train` (see
    :func:`las2.models.shared_base.freeze_base`); ``init_report`` records an initialisation from LAS2-M.

    One forward, swappable components (RAFT-Stereo's correlation implementations, timm's exportable layers): the
    pass calls ``encoding`` (group-wise volume, aggregation input, lookup pyramids), ``regression`` (soft-argmax),
    ``update_block`` (the refinement step: ``context(inp)`` once, then one call per iteration) and ``upsample``
    (softmax + context upsampling), and casts the normalised images to ``compute_format`` (dtype, memory format;
    ``None`` = unchanged). The defaults are the reference maths (the official model's operations, the training
    path). :meth:`use_inference_components` swaps in the CPU-inference or export variants on an inference copy;
    the state-dict keys of a model built here never change.
    """

    def __init__(self, config: LAS2HConfig = LAS2_H, iters: int | None = None) -> None:
        super().__init__()
        self.config = config
        self.iters = check_iters(config.iters if iters is None else iters)
        self.num_disp = config.max_disp // 4
        self.frozen_modules: tuple[str, ...] = ()
        self.init_report = None  # an las2.models.shared_base.InitReport when built with init_from
        self.normalize = ImageNormalizer()
        taps = torch.linspace(-config.radius, config.radius, 2 * config.radius + 1)
        self.register_buffer("dx", taps.view(1, 1, -1, 1), persistent=False)
        self.fnet = FeatureNet()
        self.cost_agg = CostAggregation(config.blocks, config.mlp_ratio, in_channels=self.num_disp)
        self.stem_2 = build_stem()
        self.spx_2_gru = GuidedUpsample(16, 16)
        self.spx_gru = nn.ConvTranspose2d(32, 9, 4, 2, 1)
        self.cnet = ContextNet(40, config.hidden_dim)
        self.cam = ChannelAttention(config.hidden_dim)
        self.sam = SpatialAttention()
        lookup_ch = config.levels * (2 * config.radius + 1) * (config.groups + 1)
        self.update_block: nn.Module = UpdateBlock(config.hidden_dim, lookup_ch)
        # components (no weights of their own; see the class docstring)
        self.encoding: GridSampleEncoding = GridSampleEncoding()
        self.regression: Callable[[Tensor], tuple[Tensor, Tensor]] = disparity_regression
        self.upsample: Callable[[Tensor, Tensor], Tensor] = softmax_upsample
        self.compute_format: tuple[torch.dtype | None, torch.memory_format | None] = (None, None)

    def train(self, mode: bool = True) -> LAS2H:
        super().train(mode)
        for name in self.frozen_modules:
            getattr(self, name).eval()
        return self

    def use_training_components(self, device_type: str) -> None:
        """The trainer's components, in place (state-dict keys unchanged); as
        :meth:`las2.models.las2.LAS2.use_training_components`."""
        use_training_strips(self.cost_agg, device_type)

    def use_inference_components(self, options: Any) -> None:
        """Swap in the inference components that ``options`` (an :class:`las2.deploy.inference.InferenceOptions`)
        asks for; call on an inference copy after :func:`las2.deploy.inference.transform_modules`.

        - ``fast_h`` with ``channels_last`` (CPU inference): :class:`las2.models.lookup.PixelRowEncoding`, the
          update block becomes :class:`las2.deploy.h_fast.FusedUpdateBlock` (fused conv + activation, merged GRU
          gates, hoisted context convolution, reused row buffers), float32 soft-argmax and banded upsampling
          (:func:`las2.models.upsampling.softmax_context_upsample`);
        - otherwise ``graph_ops`` (export): :class:`las2.models.lookup.GatherEncoding` (GatherElements instead of
          GridSample), :class:`las2.models.update.MergedGateUpdateBlock`, the explicit-softmax regression and
          upsampling of :mod:`las2.models.upsampling`;
        - ``precision="bf16"`` and ``channels_last`` set ``compute_format`` (the weights were cast by
          ``transform_modules``; the images are normalised in float32, then cast).
        """
        if not isinstance(self.update_block, UpdateBlock):
            raise ValueError("this LAS2-H already runs inference components (call on a fresh inference copy)")
        dtype = torch.bfloat16 if options.precision == "bf16" else None
        self.compute_format = (dtype, torch.channels_last if options.channels_last else None)
        if options.fast_h and options.channels_last:
            names = H_CPU_INFERENCE_PARTS
        elif options.graph_ops:
            names = H_EXPORT_PARTS
        else:
            return
        self.encoding = build_part("h_lookup_encoding", names["h_lookup_encoding"])
        self.regression = build_part("regression", names["regression"])
        self.upsample = build_part("upsample", names["upsample"])
        self.update_block = build_part("h_update_block", names["h_update_block"], self.update_block)

    def _to_compute(self, image: Tensor) -> Tensor:
        dtype, memory_format = self.compute_format
        if dtype is None and memory_format is None:
            return image
        return image.to(dtype=dtype or image.dtype, memory_format=memory_format or torch.preserve_format)

    def _upsample(self, disp: Tensor, mask: Tensor, stem: Tensor) -> Tensor:
        """Quarter-res δ (B×1×h×w) → full-res pixels B×1×H×W with 9 context weights from μ and s2."""
        logits = self.spx_gru(self.spx_2_gru(mask, stem))
        return self.upsample(disp * 4.0, logits)

    def _run(
        self,
        left: Tensor,
        right: Tensor,
        max_disp: int | None,
        iters: int | None,
        every: bool,
        keep_features: bool = False,
        keep_prob: bool = False,
    ) -> _Pass:
        """The forward pass. Intermediates are dropped once used; the feature lists are kept only with
        ``keep_features`` and the initial softmax only with ``keep_prob`` (None in the result otherwise)."""
        max_disp = self.config.max_disp if max_disp is None else max_disp
        if max_disp // 4 != self.num_disp:
            raise ValueError(f"max_disp {max_disp} is not supported: this model has {self.num_disp} hypotheses")
        iters = check_iters(self.iters if iters is None else iters)
        check_input_size(left, right)
        cfg = self.config
        left_n = self._to_compute(self.normalize(left))
        right_n = self._to_compute(self.normalize(right))
        stem = self.stem_2(left_n)
        feats_l = self.fnet(left_n)
        del left_n
        feats_r = self.fnet(right_n)
        del right_n
        left_p2, right_p2 = feats_l[0], feats_r[0]
        if not keep_features:
            feats_r = None
        volume = self.encoding.correlate(left_p2, right_p2, self.num_disp, cfg.groups)
        cost = self.encoding.cost(volume)
        if cost.dtype != left_p2.dtype:  # a float32 volume of a bfloat16 network
            cost = cost.to(left_p2.dtype)
        init_disp, prob = self.regression(self.cost_agg(cost, feats_l))
        del cost
        if not keep_prob:
            prob = None
        if not keep_features:
            feats_l = None

        hidden, context = self.cnet(left_p2)
        inp = self.cam(context) * context
        del context
        att = self.sam(inp)
        pyramid = self.encoding.pyramid(volume, left_p2, right_p2, cfg.levels, cfg.radius)
        del volume, left_p2, right_p2
        columns = column_index(init_disp)
        step_context = self.update_block.context(inp)
        del inp

        disp = init_disp
        predictions = []
        for step in range(iters):
            disp = disp.detach()
            upsample = every or step == iters - 1
            lookup = pyramid.lookup(disp, columns, self.dx)
            hidden, mask, delta = self.update_block(hidden, step_context, lookup, disp, att, need_mask=upsample)
            disp = disp + delta
            if upsample:
                predictions.append(self._upsample(disp, mask, stem))
        return _Pass(predictions, init_disp, prob, disp, feats_l, feats_r)

    def forward(
        self,
        left: Tensor,
        right: Tensor,
        max_disp: int | None = None,
        iters: int | None = None,
        test_mode: bool = False,
        kd_mode: bool = False,
        jetson_mode: bool = False,
    ) -> Tensor | list[Tensor] | tuple[list[Tensor], list[Tensor], list[Tensor]]:
        """See the class docstring. ``jetson_mode`` is accepted and ignored (as in the official code)."""
        result = self._run(left, right, max_disp, iters, every=not test_mode, keep_features=kd_mode and not test_mode)
        if test_mode:
            return result.predictions[-1]
        init_bilinear = (
            F.interpolate(result.init_disp, size=left.shape[-2:], mode="bilinear", align_corners=False) * 4.0
        )
        predictions = result.predictions[::-1] + [init_bilinear]
        if kd_mode:
            return predictions, result.feats_l, result.feats_r
        return predictions

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor, iters: int | None = None) -> tuple[Tensor, Tensor]:
        """Inference with confidence.

        Returns (disparity B×1×H×W in pixels — what ``forward(..., iters=iters, test_mode=True)`` returns —,
        confidence B×1×H×W in [0, 1]). Confidence is :func:`las2.models.confidence.confidence_map` of the
        initial 1/4 cost-volume softmax around the initial (pre-GRU) estimate: exp(−σ) of its spread σ, smoothed
        and resized bilinearly to full resolution. It rates how peaked the matching cost is; it does not see the
        GRU's corrections.
        """
        result = self._run(left, right, None, iters, every=False, keep_prob=True)
        return result.predictions[-1], confidence_map(result.prob, result.init_disp, left.shape[-2:])


# Record: the facts las2 keeps about LAS2-H (see las2.models.records) -----------------------------------------


def build_las2_h(iters: int = 4) -> LAS2H:
    """LAS2-H with random initialisation and ``iters`` default refinement steps (forward's ``iters=None``)."""
    return LAS2H(LAS2_H, iters=iters)


register(
    ModelRecord(
        name="las2-h",
        build=build_las2_h,
        description="LAS2-H: iterative (selective GRU, 4 iterations by default) on M's aggregation, 11.6 M parameters",
        label="LAS2-H",
        config=LAS2_H,
        model_class=LAS2H,
        hub_repo="tomtomtommi/LiteAnyStereoV2",  # the authors' release
        official_file="LAS2_H.pth",
        agg_blocks=30,  # M's aggregation, plus the iterative tail
        iterative=True,
        init_from="las2-m",
    )
)
