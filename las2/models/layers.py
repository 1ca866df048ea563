"""Small building blocks shared by every LAS2 module.

Key names follow the official checkpoints: a ``ConvNormAct`` keeps its layers in ``.block`` (``block.0`` the
convolution, ``block.1`` the norm), and a FasterNet block keeps ``spatial_mixing.partial_conv3`` and ``mlp.{0,1,3}``.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from las2.models.parts import register_part


class ConvNormAct(nn.Module):
    """A convolution followed by optional norm and activation, stored as ``self.block`` (nn.Sequential).

    The official code wraps these layers in a ``block`` Sequential, so the state-dict keys are
    ``<name>.block.0.weight`` (conv) and ``<name>.block.1.*`` (BatchNorm, when present).
    """

    def __init__(self, conv: nn.Module, norm: nn.Module | None = None, act: nn.Module | None = None) -> None:
        super().__init__()
        layers: list[nn.Module] = [conv]
        if norm is not None:
            layers.append(norm)
        if act is not None:
            layers.append(act)
        self.block = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.block(x)


def instance_norm(channels: int) -> nn.InstanceNorm2d:
    """InstanceNorm2d as LAS2 uses it: eps 1e-5, no affine parameters, no running statistics (no state-dict keys)."""
    return nn.InstanceNorm2d(channels, eps=1e-5, affine=False, track_running_stats=False)


class PartialConv3(nn.Module):
    """FasterNet partial convolution: a 3×3 conv on the first ``dim // 4`` channels, the rest copied in place.

    Input and output: B×dim×H×W. Output = cat[conv(x[:, :dim/4]), x[:, dim/4:]].
    """

    def __init__(self, dim: int, n_div: int = 4) -> None:
        super().__init__()
        self.dim_conv = dim // n_div
        self.dim_untouched = dim - self.dim_conv
        self.partial_conv3 = nn.Conv2d(self.dim_conv, self.dim_conv, 3, 1, 1, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        x1, x2 = torch.split(x, [self.dim_conv, self.dim_untouched], dim=1)
        return torch.cat((self.partial_conv3(x1), x2), dim=1)


class FasterNetBlock(nn.Module):
    """FasterNet MLP block of width ``dim`` with hidden width ``int(mlp_ratio * dim)``.

    y = x + Conv1×1(hidden→dim)(GELU(BN(Conv1×1(dim→hidden)(PConv(x))))). Shape-preserving: B×dim×H×W.
    Keys: ``spatial_mixing.partial_conv3.weight``, ``mlp.0.weight``, ``mlp.1.*`` (BN), ``mlp.3.weight``.
    """

    def __init__(self, dim: int, mlp_ratio: float) -> None:
        super().__init__()
        hidden = int(mlp_ratio * dim)
        self.spatial_mixing = PartialConv3(dim)
        self.mlp = nn.Sequential(
            nn.Conv2d(dim, hidden, 1, bias=False),
            nn.BatchNorm2d(hidden),
            nn.GELU(approximate="none"),
            nn.Conv2d(hidden, dim, 1, bias=False),
        )

    def forward(self, x: Tensor) -> Tensor:
        return x + self.mlp(self.spatial_mixing(x))


# the "fasternet_block" slot: a trained block → a module computing the same function (the reference keeps the
# block itself; the GEMM and oneDNN forms register from las2.deploy.blocks)
register_part("fasternet_block", "reference")(lambda block, **_: block)


class FasterNetResidual(nn.Module):
    """Aggregation block: an optional 3×3 stride-``stride`` projection (conv + BN) then a FasterNet block.

    B×in_ch×H×W → B×out_ch×(H/stride)×(W/stride). The projection exists only when ``stride != 1`` or
    ``in_ch != out_ch`` (keys ``proj.0``, ``proj.1``); otherwise it is an identity without keys.
    """

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        if stride != 1 or in_ch != out_ch:
            self.proj: nn.Module = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False), nn.BatchNorm2d(out_ch)
            )
        else:
            self.proj = nn.Identity()
        self.block = FasterNetBlock(out_ch, mlp_ratio)

    def forward(self, x: Tensor) -> Tensor:
        return self.block(self.proj(x))
