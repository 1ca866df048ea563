"""LAS2-S/M/L: the feed-forward Lite Any Stereo V2 models.

Pipeline (see ARCHITECTURE.md): normalize → FeatureNet on each view → correlation volume (48 hypotheses at 1/4)
→ CostAggregation → soft-argmax at 1/4 → context upsampling ×4 with weights from the left image.

There is one forward. The parameter-free steps are swappable components, attributes set in ``__init__`` to
the reference implementations, RAFT-Stereo / timm style: ``normalize`` (:class:`ImageNormalizer`), and the
parts filled by name from the slots of :mod:`las2.models.parts` — ``correlation``
(:class:`las2.models.cost_volume.Correlation` of a ``"correlation"`` method), ``regression`` and ``upsample``
(the ``"regression"`` and ``"upsample"`` slots of :mod:`las2.models.upsampling`), their names in ``parts`` —
and the flags ``batch_views`` and ``renormalize_left``. :meth:`LAS2.use_inference_components` swaps in the
fast, exportable or low-precision variants (called by :func:`las2.deploy.inference.optimize_for_inference` and
so by the ONNX export); none has parameters, so the state dict is the same whichever is in use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.aggregation import CostAggregation, use_training_strips
from las2.models.confidence import quarter_confidence, upsample_confidence
from las2.models.cost_volume import CORRELATION_METHODS, Correlation
from las2.models.neck import FeatureNet
from las2.models.parts import build_part
from las2.models.records import ModelRecord, register
from las2.models.upsampling import build_context_head

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
MAX_DISPARITY = 192


@dataclass(frozen=True)
class LAS2Config:
    """Hyper-parameters of a feed-forward variant."""

    name: str
    blocks: tuple[int, int, int]
    mlp_ratio: float
    max_disp: int = MAX_DISPARITY


def normalize_image(image: Tensor, mean: Tensor, std: Tensor, dtype: torch.dtype, channels_last: bool) -> Tensor:
    """(image / 255 − mean) / std as one multiply-add, written as ``dtype`` in the requested memory format.

    The fused form of :class:`ImageNormalizer` (equal to float rounding).

    Args:
        image: B×3×H×W RGB in 0..255 (float, or uint8: normalised in place in its float32 copy).
        mean, std: 1×3×1×1 per-channel ImageNet statistics (of 0..1 images).
    Returns:
        B×3×H×W normalised image.
    """
    scale = 1.0 / (255.0 * std.float())
    shift = -mean.float() / std.float()
    pixels = image.float()
    # (addcmul reading uint8 directly converts element by element: 2-3× slower than the float copy)
    layout = torch.channels_last if channels_last else torch.contiguous_format
    if dtype == torch.float32:  # written once, in the requested layout
        copied = pixels is not image and pixels.is_contiguous(memory_format=layout)
        return torch.addcmul(
            shift, pixels, scale, out=pixels if copied else torch.empty_like(pixels, memory_format=layout)
        )
    out = torch.addcmul(shift, pixels, scale, out=pixels if pixels is not image else None)
    return out.to(dtype, memory_format=layout)


class ImageNormalizer(nn.Module):
    """x_n = (x / 255 − mean) / std per channel, for B×3×H×W RGB in 0..255 (buffers are not in the state dict).

    The normalisation component. By default it is the reference: the formula above, contiguous, in the input's
    dtype (float32 for uint8 input). Inference copies set ``fused`` (one :func:`normalize_image` pass from
    float32 or uint8 input),
    ``output_dtype`` (the network's compute dtype, e.g. bfloat16; None: keep the dtype) and ``channels_last``
    (the output's memory format) so that the image reaches the first convolution in the form it runs in.
    """

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.fused = False
        self.output_dtype: torch.dtype | None = None
        self.channels_last = False

    def forward(self, image: Tensor) -> Tensor:
        if self.fused:
            dtype = self.output_dtype or torch.float32
            return normalize_image(image, self.image_mean, self.image_std, dtype, self.channels_last)
        out = ((image / 255.0 - self.image_mean) / self.image_std).contiguous()
        if self.output_dtype is not None and out.dtype != self.output_dtype:
            out = out.to(self.output_dtype)
        if self.channels_last:
            out = out.contiguous(memory_format=torch.channels_last)
        return out

    def extra_repr(self) -> str:
        if not (self.fused or self.output_dtype or self.channels_last):
            return ""
        return f"fused={self.fused}, output_dtype={self.output_dtype}, channels_last={self.channels_last}"


def check_input_size(left: Tensor, right: Tensor) -> None:
    """Raise ValueError unless both views are B×3×H×W of equal size with H and W multiples of 32.

    Raises TypeError for inputs that are not tensors (e.g. numpy arrays), saying how to convert them.
    """
    for view in (left, right):
        if not isinstance(view, Tensor):
            raise TypeError(
                f"expected torch.Tensor images (B×3×H×W float, 0..255), got {type(view).__module__}."
                f"{type(view).__name__}: convert with torch.from_numpy(array), or use las2.StereoMatcher.predict, "
                "which takes numpy images, paths and PIL images of any size"
            )
    if left.shape != right.shape:
        raise ValueError(f"left and right must have the same shape, got {tuple(left.shape)} and {tuple(right.shape)}")
    if left.dim() != 4 or left.shape[1] != 3:
        raise ValueError(f"expected B×3×H×W images, got shape {tuple(left.shape)}")
    h, w = left.shape[-2:]
    if h % 32 or w % 32:
        raise ValueError(f"H and W must be multiples of 32 (got {h}×{w}); pad with las2.inference.api.InputPadder")


class _Pass(NamedTuple):
    """What one pass of :meth:`LAS2._run` computes (features only when asked to keep them)."""

    disparity: Tensor  # B×1×H×W, full-resolution px (context-upsampled)
    quarter: Tensor  # B×1×h×w, soft-argmax at 1/4, in hypotheses (quarter-resolution px)
    confidence: Tensor | None  # B×1×H×W in [0, 1], when asked for
    features_left: list[Tensor] | None
    features_right: list[Tensor] | None


REFERENCE_PARTS = {"correlation": "reference", "regression": "reference", "upsample": "reference"}
"""The implementations LAS2-S/M/L are built with: the authors' computation."""


class LAS2(nn.Module):
    """A feed-forward LAS2 model (S, M or L).

    Inputs to :meth:`forward`: ``left``, ``right`` B×3×H×W RGB in 0..255 (float or uint8; H, W multiples of 32).
    Outputs (disparities in full-resolution pixels, left view, left pixel x matches right x − d):

    - ``test_mode=True``: B×1×H×W context-upsampled disparity.
    - default: ``[disp_up, disp_bilinear]`` (the second is the 1/4 estimate resized bilinearly × 4).
    - ``kd_mode=True``: ``([disp_up, disp_bilinear], features_left, features_right)`` with feature lists
      [p2 (40 ch, 1/4), p3 (80, 1/8), p4 (160, 1/16), c5 (320, 1/32)].

    Components (parameter-free, swappable; the module docstring lists them): ``normalize``, ``correlation``,
    ``regression``, ``upsample``, ``batch_views``, ``renormalize_left``. ``correlation_backward`` (``"fused"`` or
    ``"autograd"``) is how training differentiates the reference cost volume.
    """

    def __init__(self, config: LAS2Config) -> None:
        super().__init__()
        self.config = config
        self.num_disp = config.max_disp // 4
        self.normalize = ImageNormalizer()
        self.fnet = FeatureNet()
        self.cost_agg = CostAggregation(config.blocks, config.mlp_ratio, in_channels=self.num_disp)
        self.refine_1, self.stem_2, self.refine_2, self.refine_3 = build_context_head()
        self.parts: dict[str, str] = {}
        """The implementation name of each part slot in use (``correlation``, ``regression``, ``upsample``)."""
        self.use_parts(REFERENCE_PARTS)
        self.batch_views = False  # run the feature net once on both views stacked as a batch of 2B
        # normalise the left view again for the context head instead of keeping its normalised image through the
        # encoder and the aggregation (a full-resolution 3-channel map less in memory, for one more cheap pass)
        self.renormalize_left = True

    @property
    def correlation_backward(self) -> str:
        """How training differentiates the cost volume: ``"fused"`` (las2.models.cost_volume) or ``"autograd"``."""
        return self.correlation.backward

    @correlation_backward.setter
    def correlation_backward(self, value: str) -> None:
        self.correlation.backward = value

    def use_training_components(self, device_type: str) -> None:
        """Swap in the training variants of the components, in place (weights and state-dict keys unchanged).

        On the CPU (``device_type == "cpu"``) the cost aggregation's horizontal strip convolutions run transposed
        (:func:`las2.models.aggregation.horizontal_strip_transposed`: the same function up to float summation
        order, with a several times faster backward). Called by :class:`las2.train.trainer.Trainer`.
        """
        use_training_strips(self.cost_agg, device_type)

    def use_inference_components(self, options: Any) -> None:
        """Swap in the inference variants of the components, in place (the weights are not touched).

        Called by :func:`las2.deploy.inference.optimize_for_inference` after its module transforms. Reads these
        fields of ``options`` (an :class:`las2.deploy.inference.InferenceOptions`):

        - ``fast_correlation``: ``"band"``, ``"inplace"``, ``"gather"`` or None (the reference volume);
        - ``graph_ops``: loop-free export forms (:func:`~las2.models.upsampling.graph_disparity_regression`,
          :func:`~las2.models.upsampling.graph_context_upsample`, the reference normaliser);
        - ``fast_upsample``: the banded softmax + context upsampling (when not ``graph_ops``);
        - ``batch_views``: one feature-net pass on both views;
        - ``channels_last``: the normalised image and the cost volume in channels-last memory;
        - ``precision``: ``"bf16"`` writes the normalised image in bfloat16 (the weights were cast already);
          the regression, confidence and upsampling stay float32. bf16 keeps the normalised left image for the
          context head (``renormalize_left = False``): it is half the size there, and the pass it saves is a
          larger share of the faster forward.
        """
        channels_last = bool(options.channels_last)
        bf16 = options.precision == "bf16"
        method = options.fast_correlation or "reference"
        if method not in CORRELATION_METHODS:
            raise ValueError(f"fast_correlation must be one of {CORRELATION_METHODS[1:]} or None, got {method!r}")
        self.normalize.fused = not options.graph_ops
        self.normalize.output_dtype = torch.bfloat16 if bf16 else None
        self.normalize.channels_last = channels_last
        self.use_parts(
            {
                "correlation": method,
                "regression": "graph" if options.graph_ops else "pixel_row",
                "upsample": "graph" if options.graph_ops else ("banded" if options.fast_upsample else "reference"),
            },
            channels_last=channels_last,
        )
        self.batch_views = bool(options.batch_views)
        self.renormalize_left = not bf16

    def use_parts(self, names: dict[str, str], channels_last: bool = False) -> None:
        """Fill the part slots by name: ``names`` maps ``correlation``, ``regression`` and ``upsample`` to
        registered implementations (:func:`las2.models.parts.part_names`); ``channels_last``: the correlation's
        output layout. The training backward of the correlation is kept."""
        backward = self.correlation.backward if "correlation" in self.parts else "fused"
        self.correlation = Correlation(names["correlation"], backward, channels_last)
        self.regression = build_part("regression", names["regression"])
        self.upsample = build_part("upsample", names["upsample"])
        self.parts = {slot: names[slot] for slot in ("correlation", "regression", "upsample")}

    def _features(self, left_n: Tensor, right: Tensor, keep_right: bool) -> tuple[list[Tensor], list[Tensor]]:
        """Feature lists of the normalised left image and of ``right`` (normalised here); without
        ``keep_right`` only the right p2 is kept.

        In training the left view runs first (the order in which BatchNorm updates its running statistics).
        Otherwise the right view runs first, so that its other levels and its normalised image are freed
        before the left view runs (the outputs do not depend on the order in eval mode).
        """
        if self.batch_views:  # inference option: in training BatchNorm would see one batch of 2B
            b = left_n.shape[0]
            both = self.fnet(torch.cat([left_n, self.normalize(right)], dim=0))
            feats_r = [f[b:] for f in (both if keep_right else both[:1])]
            return [f[:b] for f in both], feats_r
        if self.training:
            feats_l = self.fnet(left_n)
            feats_r = self.fnet(self.normalize(right))
            return feats_l, feats_r if keep_right else feats_r[:1]
        feats_r = self.fnet(self.normalize(right))
        if not keep_right:
            feats_r = feats_r[:1]
        return self.fnet(left_n), feats_r

    def _run(self, left: Tensor, right: Tensor, keep_features: bool = False, confidence: bool = False) -> _Pass:
        """The forward pass. Intermediates are dropped as soon as they are used (unless ``keep_features``)."""
        check_input_size(left, right)
        left_n = self.normalize(left)
        feats_l, feats_r = self._features(left_n, right, keep_features)
        if self.renormalize_left:
            left_n = None
        cost = self.correlation(feats_l[0], feats_r[0], self.num_disp)
        if not keep_features:
            feats_r = None
        logits = self.cost_agg(cost, feats_l)
        del cost
        if not keep_features:
            feats_l = feats_l[:1]  # the context head needs only p2
        disp, prob = self.regression(logits)
        del logits
        conf = quarter_confidence(prob, disp) if confidence else None  # brought to full size last
        del prob
        context = self.refine_2(
            self.refine_1(feats_l[0]), self.stem_2(self.normalize(left) if left_n is None else left_n)
        )
        del left_n
        if not keep_features:
            feats_l = None
        weight_logits = self.refine_3(context)
        del context
        disparity = self.upsample(disp * 4.0, weight_logits)
        del weight_logits
        if conf is not None:
            conf = upsample_confidence(conf, left.shape[-2:])
        return _Pass(disparity, disp, conf, feats_l, feats_r)

    def forward(
        self,
        left: Tensor,
        right: Tensor,
        max_disp: int = MAX_DISPARITY,
        test_mode: bool = False,
        kd_mode: bool = False,
        jetson_mode: bool = False,
    ) -> Tensor | list[Tensor] | tuple[list[Tensor], list[Tensor], list[Tensor]]:
        if max_disp // 4 != self.num_disp:
            raise ValueError(f"max_disp {max_disp} is not supported: this model has {self.num_disp} hypotheses")
        out = self._run(left, right, keep_features=kd_mode and not test_mode)
        if test_mode:
            return out.disparity
        disp_bilinear = F.interpolate(out.quarter, size=left.shape[-2:], mode="bilinear", align_corners=False) * 4.0
        predictions = [out.disparity, disp_bilinear]
        if kd_mode:
            return predictions, out.features_left, out.features_right
        return predictions

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor) -> tuple[Tensor, Tensor]:
        """Inference with confidence.

        Returns (disparity B×1×H×W in pixels — identical to ``test_mode=True`` —, confidence B×1×H×W in [0, 1]).
        Confidence is :func:`las2.models.confidence.confidence_map` of the 1/4 cost-volume softmax: exp(−σ) of its
        spread σ (in hypotheses), smoothed and resized bilinearly to full resolution.
        """
        out = self._run(left, right, confidence=True)
        return out.disparity, out.confidence


LAS2_S = LAS2Config("las2-s", (1, 2, 4), 4.0)
LAS2_M = LAS2Config("las2-m", (4, 8, 16), 4.0)
LAS2_L = LAS2Config("las2-l", (8, 16, 32), 8.0)


# Records: the facts las2 keeps about each model (see las2.models.records) ------------------------------------


AUTHORS_HUB_REPO = "tomtomtommi/LiteAnyStereoV2"
"""The authors' Hugging Face repository of the LAS2 checkpoints (``LAS2_{S,M,L,H}.pth``)."""


def _record(config: LAS2Config, label: str, agg_blocks: int, about: str, shipped: str | None = None) -> ModelRecord:
    return ModelRecord(
        name=config.name,
        build=partial(LAS2, config),
        description=f"{label}: feed-forward, {about}",
        label=label,
        config=config,
        model_class=LAS2,
        hub_repo=AUTHORS_HUB_REPO,
        official_file=f"{label.replace('-', '_')}.pth",  # the file name in the authors' release
        shipped_file=shipped,
        agg_blocks=agg_blocks,
    )


register(_record(LAS2_S, "LAS2-S", 9, "aggregation depths (1, 2, 4), 6.0 M parameters", "las2_s.safetensors"))
register(_record(LAS2_M, "LAS2-M", 30, "aggregation depths (4, 8, 16), 10.4 M parameters"))
register(_record(LAS2_L, "LAS2-L", 58, "aggregation depths (8, 16, 32), MLP ratio 8, 27.1 M parameters"))
