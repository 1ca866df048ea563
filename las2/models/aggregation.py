"""2-D U-Net cost aggregation with left-image attention (the ``cost_agg`` module)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.models.layers import FasterNetResidual
from las2.models.parts import register_part

STRIP_MODES = ("direct", "transposed")


def horizontal_strip_transposed(conv: nn.Conv2d, x: Tensor) -> Tensor:
    """A depthwise 1×k convolution ``conv`` applied as the k×1 convolution of the transposed map.

    Same values as ``conv(x)`` up to float summation order. On the CPU the backward of a 1×k depthwise
    convolution is several times slower than that of a k×1 one (oneDNN), so training runs the horizontal strips
    this way. x: B×C×h×w → B×C×h×w (its strides are those of a transposed tensor).
    """
    pad_y, pad_x = conv.padding  # type: ignore[misc]
    weight = conv.weight.transpose(2, 3)
    return F.conv2d(x.transpose(2, 3), weight, conv.bias, padding=(pad_x, pad_y), groups=conv.groups).transpose(2, 3)


def _keeps_dtype(target: Tensor, other: Tensor) -> bool:
    """Whether ``target ∘ other`` has ``target``'s dtype (under autocast a float32 term promotes a bf16 / fp16 one)."""
    return torch.result_type(target, other) == target.dtype


def add_into(target: Tensor, other: Tensor) -> Tensor:
    """target + other, written into ``target`` unless the sum has another dtype (then a new tensor, as ``+``
    gives). In place is safe for autograd: a sum saves nothing."""
    return target.add_(other) if _keeps_dtype(target, other) else target + other


class StripAttention(nn.Module):
    """Multi-scale strip-convolution attention (MSCA) guided by a left-image feature.

    a = Conv1×1(guide); A = Conv1×1(a + strip7(a) + strip11(a) + strip21(a)); returns A ⊙ cost.
    Each strip is a depthwise 1×k then k×1 convolution. The gate is unbounded (no sigmoid, no residual).

    Args (forward):
        cost: B×dim×h×w aggregation features.
        guide: B×guide_dim×h×w left-image features at the same resolution.

    ``strip_mode`` (a component switch, no weights): ``"direct"`` (the reference) runs the 1×k convolutions as
    they are; ``"transposed"`` runs them with :func:`horizontal_strip_transposed` (faster backward on the CPU;
    what training uses).
    """

    def __init__(self, dim: int, guide_dim: int) -> None:
        super().__init__()
        self.conv0 = nn.Conv2d(guide_dim, dim, 1)
        for index, k in enumerate((7, 11, 21)):
            self.add_module(f"conv{index}_1", nn.Conv2d(dim, dim, (1, k), padding=(0, k // 2), groups=dim))
            self.add_module(f"conv{index}_2", nn.Conv2d(dim, dim, (k, 1), padding=(k // 2, 0), groups=dim))
        self.conv3 = nn.Conv2d(dim, dim, 1)
        self.strip_mode = "direct"

    def _horizontal(self, conv: nn.Conv2d, x: Tensor) -> Tensor:
        return horizontal_strip_transposed(conv, x) if self.strip_mode == "transposed" else conv(x)

    def forward(self, cost: Tensor, guide: Tensor) -> Tensor:
        a = self.conv0(guide)
        # the branches are summed in place as they come (a sum saves nothing for backward): one strip map
        # alive at a time, in the reference's order of additions
        total = a + self.conv0_2(self._horizontal(self.conv0_1, a))
        total = add_into(total, self.conv1_2(self._horizontal(self.conv1_1, a)))
        total = add_into(total, self.conv2_2(self._horizontal(self.conv2_1, a)))
        del a
        gate = self.conv3(total)
        del total
        if gate.requires_grad or cost.requires_grad or not _keeps_dtype(gate, cost):
            return gate * cost
        return gate.mul_(cost)  # nothing to differentiate: the gate map becomes the output


# the "strip_attention" slot: a trained attention → a module computing the same function (the reference keeps the
# attention itself; the oneDNN form registers from las2.deploy.blocks)
register_part("strip_attention", "reference")(lambda attention: attention)


def _stack(count: int, channels: int, mlp_ratio: float) -> nn.Sequential:
    return nn.Sequential(*[FasterNetResidual(channels, channels, 1, mlp_ratio) for _ in range(count)])


class CostAggregation(nn.Module):
    """U-Net over the correlation volume, disparity as channels: 1/4 → 1/8 → 1/16 → back to 1/4.

    Args:
        blocks: FasterNet blocks per level, (1, 2, 4) for S, (4, 8, 16) for M and H, (8, 16, 32) for L.
        mlp_ratio: MLP expansion r (4 for S/M/H, 8 for L).
        in_channels: number of disparity hypotheses D (48).
        guide_channels: channels of the left features p2, p3, p4 (40, 80, 160).

    Forward: cost B×D×h×w and the left feature list [p2, p3, p4, ...] → logits B×D×h×w (non-negative).
    """

    def __init__(
        self,
        blocks: tuple[int, int, int] = (1, 2, 4),
        mlp_ratio: float = 4.0,
        in_channels: int = 48,
        guide_channels: tuple[int, int, int] = (40, 80, 160),
    ) -> None:
        super().__init__()
        c = in_channels
        self.blocks = tuple(blocks)
        self.conv0 = _stack(blocks[0], c, mlp_ratio)
        self.conv1 = FasterNetResidual(c, 2 * c, 2, mlp_ratio)
        self.conv2 = _stack(blocks[1] - 1, 2 * c, mlp_ratio)
        self.conv3 = FasterNetResidual(2 * c, 4 * c, 2, mlp_ratio)
        self.conv4 = _stack(blocks[2] - 1, 4 * c, mlp_ratio)
        self.conv5 = nn.Sequential(
            nn.ConvTranspose2d(4 * c, 2 * c, 3, 2, 1, output_padding=1, bias=False), nn.BatchNorm2d(2 * c)
        )
        self.conv6 = nn.Sequential(
            nn.ConvTranspose2d(2 * c, c, 3, 2, 1, output_padding=1, bias=False), nn.BatchNorm2d(c)
        )
        self.redir1 = FasterNetResidual(c, c, 1, mlp_ratio)
        self.redir2 = FasterNetResidual(2 * c, 2 * c, 1, mlp_ratio)
        self.att0 = StripAttention(c, guide_channels[0])
        self.att2 = StripAttention(2 * c, guide_channels[1])
        self.att4 = StripAttention(4 * c, guide_channels[2])

    def set_strip_mode(self, mode: str) -> None:
        """``strip_mode`` of the three attention blocks (:class:`StripAttention`): ``"direct"`` or ``"transposed"``."""
        if mode not in STRIP_MODES:
            raise ValueError(f"strip mode must be one of {STRIP_MODES}, got {mode!r}")
        for attention in (self.att0, self.att2, self.att4):
            attention.strip_mode = mode

    def forward(self, cost: Tensor, left_features: list[Tensor]) -> Tensor:
        x = self.att0(self.conv0(cost), left_features[0])
        t2 = self.att2(self.conv2(self.conv1(x)), left_features[1])
        t4 = self.att4(self.conv4(self.conv3(t2)), left_features[2])
        # skip sums and ReLUs in place on the upsampled map (neither the sum nor the transposed convolution
        # and BatchNorm before it save that map for backward; ReLU saves its output)
        t5 = torch.relu_(add_into(self.conv5(t4), self.redir2(t2)))
        del t4, t2
        return torch.relu_(add_into(self.conv6(t5), self.redir1(x)))


def use_training_strips(aggregation: CostAggregation, device_type: str) -> None:
    """The strip mode training uses on ``device_type``: ``"transposed"`` on the CPU (faster backward), else
    ``"direct"``."""
    aggregation.set_strip_mode("transposed" if device_type == "cpu" else "direct")
