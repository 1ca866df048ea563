"""LAS2-S/M/L: the feed-forward Lite Any Stereo V2 models.

Pipeline (see ARCHITECTURE.md): normalize → FeatureNet on each view → correlation volume (48 hypotheses at 1/4)
→ CostAggregation → soft-argmax at 1/4 → context upsampling ×4 with weights from the left image.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.aggregation import CostAggregation
from las2.models.confidence import confidence_map
from las2.models.cost_volume import correlation_volume
from las2.models.neck import FeatureNet
from las2.models.upsampling import (
    build_context_head,
    context_upsample,
    context_weights,
    disparity_regression,
)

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


class ImageNormalizer(nn.Module):
    """x_n = (x / 255 − mean) / std per channel, for B×3×H×W RGB in 0..255 (buffers are not in the state dict)."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, image: Tensor) -> Tensor:
        return ((image / 255.0 - self.image_mean) / self.image_std).contiguous()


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
        raise ValueError(f"H and W must be multiples of 32 (got {h}×{w}); pad with las2.api.InputPadder")


class LAS2(nn.Module):
    """A feed-forward LAS2 model (S, M or L).

    Inputs to :meth:`forward`: ``left``, ``right`` B×3×H×W RGB in 0..255 (float; H, W multiples of 32).
    Outputs (disparities in full-resolution pixels, left view, left pixel x matches right x − d):

    - ``test_mode=True``: B×1×H×W context-upsampled disparity.
    - default: ``[disp_up, disp_bilinear]`` (the second is the 1/4 estimate resized bilinearly × 4).
    - ``kd_mode=True``: ``([disp_up, disp_bilinear], features_left, features_right)`` with feature lists
      [p2 (40 ch, 1/4), p3 (80, 1/8), p4 (160, 1/16), c5 (320, 1/32)].
    """

    def __init__(self, config: LAS2Config) -> None:
        super().__init__()
        self.config = config
        self.num_disp = config.max_disp // 4
        self.normalize = ImageNormalizer()
        self.fnet = FeatureNet()
        self.cost_agg = CostAggregation(config.blocks, config.mlp_ratio, in_channels=self.num_disp)
        self.refine_1, self.stem_2, self.refine_2, self.refine_3 = build_context_head()
        # how training differentiates the cost volume: "fused" (las2.models.cost_volume) or "autograd"
        self.correlation_backward = "fused"

    def _predict(self, left: Tensor, right: Tensor) -> tuple[Tensor, Tensor, Tensor, list[Tensor], list[Tensor]]:
        """(full-res disparity B×1×H×W, 1/4 disparity B×1×h×w, probabilities B×D×h×w, left and right features)."""
        check_input_size(left, right)
        left_n = self.normalize(left)
        feats_l, feats_r = self.fnet(left_n), self.fnet(self.normalize(right))
        cost = correlation_volume(feats_l[0], feats_r[0], self.num_disp, self.correlation_backward)
        disp, prob = disparity_regression(self.cost_agg(cost, feats_l))
        weights = context_weights(self.refine_1, self.stem_2, self.refine_2, self.refine_3, feats_l[0], left_n)
        return context_upsample(disp * 4.0, weights), disp, prob, feats_l, feats_r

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
        disp_up, disp, _, feats_l, feats_r = self._predict(left, right)
        if test_mode:
            return disp_up
        disp_bilinear = F.interpolate(disp, size=left.shape[-2:], mode="bilinear", align_corners=False) * 4.0
        predictions = [disp_up, disp_bilinear]
        if kd_mode:
            return predictions, feats_l, feats_r
        return predictions

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor) -> tuple[Tensor, Tensor]:
        """Inference with confidence.

        Returns (disparity B×1×H×W in pixels — identical to ``test_mode=True`` —, confidence B×1×H×W in [0, 1]).
        Confidence is :func:`las2.models.confidence.confidence_map` of the 1/4 cost-volume softmax: exp(−σ) of its
        spread σ (in hypotheses), smoothed and resized bilinearly to full resolution.
        """
        disp_up, disp, prob, _, _ = self._predict(left, right)
        return disp_up, confidence_map(prob, disp, left.shape[-2:])


LAS2_S = LAS2Config("las2-s", (1, 2, 4), 4.0)
LAS2_M = LAS2Config("las2-m", (4, 8, 16), 4.0)
LAS2_L = LAS2Config("las2-l", (8, 16, 32), 8.0)


# Records: the facts las2 keeps about each model (see las2.models.records) ------------------------------------
from functools import partial  # noqa: E402

from las2.models.records import ModelRecord, register  # noqa: E402


def _record(config: LAS2Config, label: str, agg_blocks: int, about: str, shipped: str | None = None) -> ModelRecord:
    return ModelRecord(
        name=config.name,
        build=partial(LAS2, config),
        description=f"{label}: feed-forward, {about}",
        label=label,
        config=config,
        model_class=LAS2,
        official_file=f"{label.replace('-', '_')}.pth",  # the file name in the authors' release
        shipped_file=shipped,
        agg_blocks=agg_blocks,
    )


register(_record(LAS2_S, "LAS2-S", 9, "aggregation depths (1, 2, 4), 6.0 M parameters", "las2_s.safetensors"))
register(_record(LAS2_M, "LAS2-M", 30, "aggregation depths (4, 8, 16), 10.4 M parameters"))
register(_record(LAS2_L, "LAS2-L", 58, "aggregation depths (8, 16, 32), MLP ratio 8, 27.1 M parameters"))
