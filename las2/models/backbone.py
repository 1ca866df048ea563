"""FasterNet-T0 encoder, laid out as timm's ``features_only`` wrapper names it (``fnet.backbone.*``).

Stages (embed 40, depths 1/2/8/2, MLP ratio 2) give c2..c5 at 1/4, 1/8, 1/16, 1/32 with 40/80/160/320 channels.
"""

from __future__ import annotations

from torch import Tensor, nn

from las2.models.layers import FasterNetBlock

T0_WIDTHS: tuple[int, ...] = (40, 80, 160, 320)
T0_DEPTHS: tuple[int, ...] = (1, 2, 8, 2)


class PatchEmbed(nn.Module):
    """4×4 stride-4 patch embedding: B×3×H×W → B×40×H/4×W/4 (conv without bias, then BN, no activation)."""

    def __init__(self, in_ch: int = 3, dim: int = 40, patch: int = 4) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_ch, dim, patch, patch, bias=False)
        self.norm = nn.BatchNorm2d(dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(self.proj(x))


class PatchMerging(nn.Module):
    """2×2 stride-2 downsampling conv (no bias) + BN: B×C×H×W → B×C'×H/2×W/2."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.reduction = nn.Conv2d(in_ch, out_ch, 2, 2, bias=False)
        self.norm = nn.BatchNorm2d(out_ch)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(self.reduction(x))


class FasterNetStage(nn.Module):
    """``blocks(downsample(x))``; ``downsample`` is an identity (no keys) in the first stage."""

    def __init__(self, in_ch: int, dim: int, depth: int, mlp_ratio: float, downsample: bool) -> None:
        super().__init__()
        self.blocks = nn.Sequential(*[FasterNetBlock(dim, mlp_ratio) for _ in range(depth)])
        self.downsample: nn.Module = PatchMerging(in_ch, dim) if downsample else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.blocks(self.downsample(x))


class FasterNetT0(nn.Module):
    """FasterNet-T0 feature extractor returning the four stage outputs.

    Input: normalized image B×3×H×W (H, W multiples of 32). Output: [c2 B×40×H/4×W/4, c3 B×80×H/8×W/8,
    c4 B×160×H/16×W/16, c5 B×320×H/32×W/32].
    """

    def __init__(self, widths: tuple[int, ...] = T0_WIDTHS, depths: tuple[int, ...] = T0_DEPTHS) -> None:
        super().__init__()
        self.widths = tuple(widths)
        self.patch_embed = PatchEmbed(3, widths[0])
        previous = widths[0]
        for i, (dim, depth) in enumerate(zip(widths, depths, strict=True)):
            self.add_module(f"stages_{i}", FasterNetStage(previous, dim, depth, 2.0, downsample=i > 0))
            previous = dim

    def forward(self, x: Tensor) -> list[Tensor]:
        x = self.patch_embed(x)
        features = []
        for i in range(len(self.widths)):
            x = getattr(self, f"stages_{i}")(x)
            features.append(x)
        return features
