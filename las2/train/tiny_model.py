"""TinyStereoNet: a small second architecture that follows :mod:`las2.train.interface`.

It exists to show that the training recipe is not tied to LAS2 (the paper applies it to LightStereo-M and
BANet-2D too) and to keep CPU tests fast. It is *not* a LAS2 model and has no pretrained weights.

Architecture (≈ 40 k parameters): a 2-level convolutional feature net with GroupNorm (1/4: ``c4`` channels,
1/8: ``c8`` channels), a correlation volume at 1/4 with ``max_disp // 4`` hypotheses (mean over channels), a
residual 2-D aggregation over the disparity axis, soft-argmax regression, bilinear ×4 upsampling and a
full-resolution residual refinement guided by the left image.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.GroupNorm(4, cout), nn.LeakyReLU(0.1))


class TinyStereoNet(nn.Module):
    """Inputs B×3×H×W RGB in 0..255 (H, W multiples of 32); outputs as in :mod:`las2.train.interface`:
    ``[disp_refined, disp_bilinear]`` (B×1×H×W px), features ``[f4 (c4 ch, 1/4), f8 (c8 ch, 1/8)]``."""

    iterative = False

    def __init__(self, max_disp: int = 192, c4: int = 16, c8: int = 32, agg: int = 32) -> None:
        super().__init__()
        self.num_disp = max_disp // 4
        self.stem = nn.Sequential(_conv(3, c4, 2), _conv(c4, c4, 2), _conv(c4, c4))
        self.down = nn.Sequential(_conv(c4, c8, 2), _conv(c8, c8))
        self.lateral = nn.Conv2d(c8, c4, 1)
        self.agg_in = _conv(self.num_disp, agg)
        self.agg_mid = _conv(agg, agg)
        self.agg_out = nn.Conv2d(agg, self.num_disp, 3, 1, 1)
        self.refine = nn.Sequential(_conv(4, 8), nn.Conv2d(8, 1, 3, 1, 1))

    def features(self, image: Tensor) -> list[Tensor]:
        x = image / 255.0 - 0.5
        f4 = self.stem(x)
        f8 = self.down(f4)
        f4 = f4 + F.interpolate(self.lateral(f8), size=f4.shape[-2:], mode="bilinear", align_corners=False)
        return [f4, f8]

    def correlation(self, fl: Tensor, fr: Tensor) -> Tensor:
        b, c, h, w = fl.shape
        vol = fl.new_zeros(b, self.num_disp, h, w)
        for d in range(self.num_disp):
            if d == 0:
                vol[:, 0] = (fl * fr).mean(1)
            elif d < w:
                vol[:, d, :, d:] = (fl[..., d:] * fr[..., :-d]).mean(1)
        return vol

    def forward(
        self, left: Tensor, right: Tensor, test_mode: bool = False, kd_mode: bool = False
    ) -> Tensor | list[Tensor] | tuple[list[Tensor], list[Tensor], list[Tensor]]:
        if left.shape != right.shape or left.shape[-2] % 32 or left.shape[-1] % 32:
            raise ValueError(f"expected equal B×3×H×W inputs with H, W multiples of 32, got {tuple(left.shape)}")
        feats_l, feats_r = self.features(left), self.features(right)
        cost = self.correlation(feats_l[0], feats_r[0])
        cost = cost + self.agg_out(self.agg_mid(self.agg_in(cost)))
        prob = torch.softmax(cost, dim=1)
        hyp = torch.arange(self.num_disp, device=left.device, dtype=prob.dtype).view(1, -1, 1, 1)
        disp4 = (prob * hyp).sum(1, keepdim=True)
        disp_bilinear = F.interpolate(disp4, size=left.shape[-2:], mode="bilinear", align_corners=False) * 4.0
        guide = torch.cat([disp_bilinear / (4.0 * self.num_disp), left / 255.0 - 0.5], dim=1)
        disp_up = F.relu(disp_bilinear + self.refine(guide))
        if test_mode:
            return disp_up
        preds = [disp_up, disp_bilinear]
        if kd_mode:
            return preds, feats_l, feats_r
        return preds
