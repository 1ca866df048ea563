"""LAS2-H's recurrent refinement pieces: context and attention (``cnet``, ``cam``, ``sam``) and the update block.

All maps here are at 1/4 resolution (h×w); the GRU hidden state has 64 channels.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from las2.models.layers import FasterNetResidual


class ContextNet(nn.Module):
    """Initial hidden state and context input from the left matching feature p2 (B×40×h×w).

    h0 = tanh(Conv3×3(p2)), i0 = ReLU(Conv3×3(p2)); both B×64×h×w. Keys ``hidden_conv``, ``input_conv``.
    """

    def __init__(self, in_ch: int = 40, hidden_dim: int = 64) -> None:
        super().__init__()
        self.hidden_conv = nn.Conv2d(in_ch, hidden_dim, 3, 1, 1)
        self.input_conv = nn.Conv2d(in_ch, hidden_dim, 3, 1, 1)

    def forward(self, feature: Tensor) -> tuple[Tensor, Tensor]:
        return torch.tanh(self.hidden_conv(feature)), torch.relu(self.input_conv(feature))


class ChannelAttention(nn.Module):
    """CAM: ca = σ(F(mean_hw x) + F(max_hw x)), F = Conv1×1(C→C/16) → ReLU → Conv1×1(C/16→C), no biases.

    Global pooling is written as ``mean``/``amax`` over the spatial axes (no adaptive pooling modules, so it exports
    cleanly). Input B×C×h×w → gate B×C×1×1 in (0, 1). Keys ``fc.0``, ``fc.2``.
    """

    def __init__(self, channels: int = 64, reduction: int = 16) -> None:
        super().__init__()
        hidden = channels // reduction
        self.fc = nn.Sequential(
            nn.Conv2d(channels, hidden, 1, bias=False),
            nn.ReLU(),
            nn.Conv2d(hidden, channels, 1, bias=False),
        )

    def forward(self, x: Tensor) -> Tensor:
        avg = self.fc(x.mean(dim=(2, 3), keepdim=True))
        peak = self.fc(x.amax(dim=(2, 3), keepdim=True))
        return torch.sigmoid(avg + peak)


class SpatialAttention(nn.Module):
    """SAM: att = σ(Conv7×7(cat[mean_c x, max_c x])), no bias. Input B×C×h×w → B×1×h×w in (0, 1). Key ``conv``."""

    def __init__(self, kernel: int = 7) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel, 1, kernel // 2, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        pooled = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return torch.sigmoid(self.conv(pooled))


class MotionEncoder(nn.Module):
    """Encode the lookup features F (B×162×h×w) and the disparity δ (B×1×h×w) into 64 motion channels.

    c = ReLU(convc2(ReLU(convc1(F)))), e = ReLU(convd2(ReLU(convd1(δ)))), m = cat[ReLU(conv(cat[c, e])), δ]
    (δ last). Output B×64×h×w.
    """

    def __init__(self, lookup_ch: int = 162, corr_ch: int = 128, disp_ch: int = 32, out_ch: int = 64) -> None:
        super().__init__()
        self.convc1 = nn.Conv2d(lookup_ch, corr_ch, 1)
        self.convc2 = nn.Conv2d(corr_ch, corr_ch, 3, 1, 1)
        self.convd1 = nn.Conv2d(1, disp_ch, 7, 1, 3)
        self.convd2 = nn.Conv2d(disp_ch, disp_ch, 3, 1, 1)
        self.conv = nn.Conv2d(corr_ch + disp_ch, out_ch - 1, 1)

    def forward(self, disparity: Tensor, lookup: Tensor) -> Tensor:
        c = torch.relu(self.convc2(torch.relu(self.convc1(lookup))))
        e = torch.relu(self.convd2(torch.relu(self.convd1(disparity))))
        m = torch.relu(self.conv(torch.cat([c, e], dim=1)))
        return torch.cat([m, disparity], dim=1)


class ConvGRU(nn.Module):
    """A ConvGRU cell with square kernel k whose gates read a shared input ``hx``.

    z = σ(convz(hx)), r = σ(convr(hx)), q = tanh(convq(cat[r ⊙ h, x])), h' = (1 − z) ⊙ h + z ⊙ q.
    hx and cat[r·h, x] both have hidden + input channels; h, h' are B×hidden×h×w.
    """

    def __init__(self, hidden_dim: int, input_dim: int, kernel: int) -> None:
        super().__init__()
        channels = hidden_dim + input_dim
        self.convz = nn.Conv2d(channels, hidden_dim, kernel, 1, kernel // 2)
        self.convr = nn.Conv2d(channels, hidden_dim, kernel, 1, kernel // 2)
        self.convq = nn.Conv2d(channels, hidden_dim, kernel, 1, kernel // 2)

    def forward(self, h: Tensor, x: Tensor, hx: Tensor) -> Tensor:
        z = torch.sigmoid(self.convz(hx))
        r = torch.sigmoid(self.convr(hx))
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)))
        return (1 - z) * h + z * q


class SelectiveConvGRU(nn.Module):
    """Two ConvGRUs (1×1 and 3×3) blended by the spatial attention map.

    x' = ReLU(conv0(X)), hx = ReLU(conv1(cat[x', h])), h' = GRU1×1(h) ⊙ att + GRU3×3(h) ⊙ (1 − att).
    X: B×input×h×w motion input, h: B×hidden×h×w, att: B×1×h×w.
    """

    def __init__(self, hidden_dim: int = 64, input_dim: int = 128) -> None:
        super().__init__()
        self.conv0 = nn.Sequential(nn.Conv2d(input_dim, input_dim, 3, 1, 1), nn.ReLU())
        self.conv1 = nn.Sequential(nn.Conv2d(input_dim + hidden_dim, input_dim + hidden_dim, 3, 1, 1), nn.ReLU())
        self.small_gru = ConvGRU(hidden_dim, input_dim, 1)
        self.large_gru = ConvGRU(hidden_dim, input_dim, 3)

    def forward(self, att: Tensor, h: Tensor, x: Tensor) -> Tensor:
        x = self.conv0(x)
        hx = self.conv1(torch.cat([x, h], dim=1))
        return self.small_gru(h, x, hx) * att + self.large_gru(h, x, hx) * (1 - att)


class DispHead(nn.Module):
    """Disparity residual Δ (B×1×h×w, quarter-resolution pixels) from the hidden state (B×64×h×w).

    Conv3×3 → ReLU → two FasterNet blocks (r = 4) → Conv3×3(64→1). Keys ``conv.{0,2,3,4}``.
    """

    def __init__(self, hidden_dim: int = 64, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(hidden_dim, hidden_dim, 3, 1, 1),
            nn.ReLU(),
            FasterNetResidual(hidden_dim, hidden_dim, 1, mlp_ratio),
            FasterNetResidual(hidden_dim, hidden_dim, 1, mlp_ratio),
            nn.Conv2d(hidden_dim, 1, 3, 1, 1),
        )

    def forward(self, h: Tensor) -> Tensor:
        return self.conv(h)


class UpdateBlock(nn.Module):
    """One refinement step: (h, inp, F, δ, att) → (h', μ, Δ).

    X = cat[inp, MotionEncoder(δ, F)] (inp first, 128 ch); h' = SelectiveConvGRU(att, h, X); Δ = DispHead(h');
    μ = 0.25 · ReLU(Conv3×3(32→16)(ReLU(Conv3×3(64→32)(h')))), the mask feature B×16×h×w for upsampling
    (``None`` when ``need_mask`` is false: LAS2-H's test mode upsamples only the last iteration).

    This is the reference update component of :class:`las2.models.las2_h.LAS2H`: the pass calls
    :meth:`context` once on the context input and then ``forward(h, that, F, δ, att, need_mask)`` per iteration.
    :class:`MergedGateUpdateBlock` (export) and ``las2.deploy.h_fast.FusedUpdateBlock`` (CPU inference) are
    weight transforms of it with the same contract.
    """

    def __init__(self, hidden_dim: int = 64, lookup_ch: int = 162, mask_ch: tuple[int, int] = (32, 16)) -> None:
        super().__init__()
        self.encoder = MotionEncoder(lookup_ch, 128, 32, hidden_dim)
        self.gru04 = SelectiveConvGRU(hidden_dim, 2 * hidden_dim)
        self.disp_head = DispHead(hidden_dim)
        self.mask = nn.Sequential(
            nn.Conv2d(hidden_dim, mask_ch[0], 3, 1, 1),
            nn.ReLU(),
            nn.Conv2d(mask_ch[0], mask_ch[1], 3, 1, 1),
            nn.ReLU(),
        )

    def context(self, inp: Tensor) -> Tensor:
        """What :meth:`forward` takes as its context argument: the context input inp (B×64×h×w) itself."""
        return inp

    def forward(
        self, h: Tensor, inp: Tensor, lookup: Tensor, disparity: Tensor, att: Tensor, need_mask: bool = True
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        motion = self.encoder(disparity, lookup)
        h = self.gru04(att, h, torch.cat([inp, motion], dim=1))
        delta = self.disp_head(h)
        mask = 0.25 * self.mask(h) if need_mask else None
        return h, mask, delta


def dense_conv_weight(conv: nn.Module) -> tuple[Tensor, Tensor | None]:
    """(C_out×C_in×k×k weight, bias) of an ``nn.Conv2d`` or of a 1×1 convolution stored as a GEMM
    (``las2.deploy.blocks.GemmConv1x1``: ``weight_t`` C_in×C_out)."""
    if isinstance(conv, nn.Conv2d):
        return conv.weight, conv.bias
    weight_t = getattr(conv, "weight_t", None)
    if weight_t is None:
        raise TypeError(f"expected a Conv2d or a 1×1 GEMM convolution, got {type(conv).__name__}")
    return weight_t.t()[:, :, None, None], conv.bias


def conv_like(conv: nn.Module, weight: Tensor, bias: Tensor | None) -> nn.Conv2d:
    """An ``nn.Conv2d`` with ``conv``'s geometry (a GEMM 1×1 convolution counts as 1×1, no padding) and the given
    weight (its in/out channels) and bias, on the weight's device and dtype."""
    out_ch, in_ch = weight.shape[:2]
    if isinstance(conv, nn.Conv2d):
        geometry = dict(
            kernel_size=conv.kernel_size,
            stride=conv.stride,
            padding=conv.padding,
            dilation=conv.dilation,
            groups=conv.groups,
            padding_mode=conv.padding_mode,
        )
    else:
        geometry = dict(kernel_size=1)
    new = nn.Conv2d(in_ch * geometry.get("groups", 1), out_ch, bias=bias is not None, **geometry)
    with torch.no_grad():
        new.weight.copy_(weight.detach())
        if bias is not None:
            new.bias.copy_(bias.detach())
    return new.to(weight.device, weight.dtype)


class MergedGateUpdateBlock(nn.Module):
    """:class:`UpdateBlock` after two weight transforms, same function (to float rounding):

    - each ConvGRU's z and r convolutions, which read the same ``hx``, are one convolution with twice the outputs;
    - the first GRU convolution reads [inp | m | δ] and inp is the same at every iteration: its share of that
      convolution (with the bias) is :meth:`context`, computed once per pass (ONNX has no loop-invariant
      hoisting); :meth:`forward` convolves only [m | δ] and adds it.

    Built from a trained (e.g. BatchNorm-folded) :class:`UpdateBlock`, whose encoder, 1×1/3×3 q-convolutions,
    head and mask head it reuses. ``forward(h, context, F, δ, att, need_mask)`` → (h', μ or None, Δ) as
    :class:`UpdateBlock`; h B×64×h×w, F B×162×h×w, δ and att B×1×h×w.
    """

    def __init__(self, block: UpdateBlock) -> None:
        super().__init__()
        enc, gru = block.encoder, block.gru04
        small, large = gru.small_gru, gru.large_gru
        self.encoder = enc
        conv0 = gru.conv0[0]
        self.hidden = int(dense_conv_weight(small.convz)[0].shape[0])
        self.inp_ch = conv0.in_channels - dense_conv_weight(enc.conv)[0].shape[0] - 1  # conv0 reads [inp | m | δ]
        self.conv0_inp = conv_like(conv0, conv0.weight[:, : self.inp_ch], conv0.bias)
        self.conv0_motion = conv_like(conv0, conv0.weight[:, self.inp_ch :], None)
        self.conv1 = gru.conv1[0]
        self.zr_small = self._merged(small)
        self.q_small = small.convq
        self.zr_large = self._merged(large)
        self.q_large = large.convq
        self.disp_head = block.disp_head
        self.mask = block.mask

    @staticmethod
    def _merged(gru: ConvGRU) -> nn.Conv2d:
        (wz, bz), (wr, br) = dense_conv_weight(gru.convz), dense_conv_weight(gru.convr)
        return conv_like(gru.convz, torch.cat([wz, wr]), torch.cat([bz, br]))

    def context(self, inp: Tensor) -> Tensor:
        """conv0's output share (with its bias) of the context input inp (B×64×h×w) → B×128×h×w."""
        return self.conv0_inp(inp)

    def forward(
        self, h: Tensor, context: Tensor, lookup: Tensor, disparity: Tensor, att: Tensor, need_mask: bool = True
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        hidden = self.hidden
        motion = self.encoder(disparity, lookup)  # [m | δ]
        x = torch.relu(self.conv0_motion(motion) + context)
        hx = torch.relu(self.conv1(torch.cat([x, h], dim=1)))
        zr_small = torch.sigmoid(self.zr_small(hx))
        z_small, r_small = zr_small[:, :hidden], zr_small[:, hidden:]
        q_small = torch.tanh(self.q_small(torch.cat([r_small * h, x], dim=1)))
        zr_large = torch.sigmoid(self.zr_large(hx))
        z_large, r_large = zr_large[:, :hidden], zr_large[:, hidden:]
        q_large = torch.tanh(self.q_large(torch.cat([r_large * h, x], dim=1)))
        h_small = h + z_small * (q_small - h)
        h_large = h + z_large * (q_large - h)
        h_new = h_large + att * (h_small - h_large)
        delta = self.disp_head(h_new)
        mask = 0.25 * self.mask(h_new) if need_mask else None
        return h_new, mask, delta
