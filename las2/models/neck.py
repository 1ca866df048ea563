"""Feature pyramid that fuses FasterNet-T0 features back to 1/4 resolution (the ``fnet`` module)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from las2.models.backbone import FasterNetT0
from las2.models.layers import ConvNormAct, instance_norm


class FPNLayer(nn.Module):
    """Upsample ``low`` ×2 and fuse it with the skip ``high``.

    u = LReLU0.2(BN(ConvT4/2/1(low))); out = LReLU0.2(BN(Conv3×3(cat[high, u]))), skip first.
    low: B×C_low×h×w, high: B×C_high×2h×2w → B×C_high×2h×2w.
    """

    def __init__(self, low_ch: int, high_ch: int) -> None:
        super().__init__()
        self.deconv = ConvNormAct(
            nn.ConvTranspose2d(low_ch, high_ch, 4, 2, 1, bias=False),
            nn.BatchNorm2d(high_ch),
            nn.LeakyReLU(0.2, inplace=True),
        )
        self.conv = ConvNormAct(
            nn.Conv2d(2 * high_ch, high_ch, 3, 1, 1, bias=False),
            nn.BatchNorm2d(high_ch),
            nn.LeakyReLU(0.2, inplace=True),
        )

    def forward(self, low: Tensor, high: Tensor) -> Tensor:
        return self.conv(torch.cat((high, self.deconv(low)), dim=1))


class FeatureNet(nn.Module):
    """FasterNet-T0 + FPN. Input: normalized image B×3×H×W (multiples of 32).

    Returns [p2 B×40×H/4×W/4 (instance-normalized, the matching feature), p3 B×80×H/8×W/8,
    p4 B×160×H/16×W/16, c5 B×320×H/32×W/32 (raw backbone output)].
    """

    def __init__(self) -> None:
        super().__init__()
        self.backbone = FasterNetT0()
        self.fpn_layer4 = FPNLayer(320, 160)
        self.fpn_layer3 = FPNLayer(160, 80)
        self.fpn_layer2 = FPNLayer(80, 40)
        self.out_conv = ConvNormAct(nn.Conv2d(40, 40, 3, 1, 1, bias=False, padding_mode="replicate"), instance_norm(40))

    def forward(self, image: Tensor) -> list[Tensor]:
        c2, c3, c4, c5 = self.backbone(image)
        p4 = self.fpn_layer4(c5, c4)
        p3 = self.fpn_layer3(p4, c3)
        p2 = self.out_conv(self.fpn_layer2(p3, c2))
        return [p2, p3, p4, c5]
