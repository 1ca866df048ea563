"""LAS2-H in export-friendly form: the function of ``LAS2H.infer`` in operations onnxruntime runs fast.

:func:`las2.deploy.onnx.export_onnx` exports :class:`GraphH` for LAS2-H (``graph_ops=True``, the default). It
is built from a BatchNorm-folded copy of a trained :class:`las2.models.las2_h.LAS2H` and changes, per
onnxruntime profile of the model's own graph at 384×1248 (``benchmarks/ort_profile.py --model h``):

- the 1-D lookup: the model samples with ``F.grid_sample`` on N×C×1×n arrays (ONNX GridSample, 18 % of the
  time); here :func:`gather_linear` reads the two neighbours with GatherElements and interpolates;
- the final upsampling's 9-way softmax is written as ReduceMax/Exp/ReduceSum/Div (onnxruntime's Softmax on a
  non-last axis transposes twice) and the soft-argmax uses an integer range
  (:func:`las2.deploy.fast_ops.graph_context_upsample`, :func:`~las2.deploy.fast_ops.graph_disparity_regression`);
- the update step (:class:`GraphUpdateStep`): each ConvGRU's z and r convolutions are one convolution with twice
  the outputs, and the constant context input's share of the first GRU convolution is computed once per pass
  instead of at every iteration (ONNX has no loop-invariant hoisting);
- the mask head runs for the last iteration only.

Outputs equal ``LAS2H.infer``'s to float rounding (the export check bounds the difference at 1e-3 px).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def gather_linear(volume: Tensor, positions: Tensor) -> Tensor:
    """1-D linear interpolation of each pixel's arrays at given positions, zero outside [0, n − 1].

    The values of ``las2.models.lookup._sample`` (bilinear ``grid_sample``, ``align_corners=True``, zero
    padding, on N×C×1×n) to float rounding, from one gather of both neighbours instead of a GridSample.

    Args:
        volume: N×C×n, one C×n array per pixel.
        positions: N×1×T positions u in index units (0 … n − 1), shared by the C arrays.
    Returns:
        N×C×T samples.
    """
    n_pix, channels, n = volume.shape
    taps = positions.shape[-1]
    lower = torch.floor(positions)
    frac = positions - lower
    index0 = lower.clamp(0, n - 1)
    index1 = (lower + 1).clamp(0, n - 1)
    # weight of a neighbour outside the array is 0 (zero padding)
    w0 = (1.0 - frac) * ((lower >= 0) & (lower <= n - 1)).to(volume.dtype)
    w1 = frac * ((lower >= -1) & (lower <= n - 2)).to(volume.dtype)
    index = torch.cat([index0, index1], dim=-1).to(torch.int64).expand(n_pix, channels, 2 * taps)
    both = torch.gather(volume, 2, index)
    return both[..., :taps] * w0 + both[..., taps:] * w1


class GraphUpdateStep(nn.Module):
    """One LAS2-H refinement step from a trained :class:`las2.models.update.UpdateBlock`, export-friendly.

    ``forward(h, inp_part, lookup, disparity, att, need_mask)`` → (h', mask μ or None, Δ): h B×64×h×w, lookup
    B×162×h×w, disparity and att B×1×h×w; ``inp_part`` is :meth:`context_part` of the context input, computed
    once per pass.
    """

    def __init__(self, block: nn.Module) -> None:
        super().__init__()
        enc, gru, head = block.encoder, block.gru04, block.disp_head
        small, large = gru.small_gru, gru.large_gru
        self.encoder = enc
        self.hidden = small.convz.out_channels
        conv0 = gru.conv0[0]
        self.inp_ch = conv0.in_channels - enc.conv.out_channels - 1  # conv0 reads [inp | m | δ]
        self.conv0_inp = _conv_like(conv0, conv0.weight[:, : self.inp_ch], conv0.bias)
        self.conv0_motion = _conv_like(conv0, conv0.weight[:, self.inp_ch :], None)
        self.conv1 = gru.conv1[0]
        self.zr_small = _conv_like(
            small.convz,
            torch.cat([small.convz.weight, small.convr.weight]),
            torch.cat([small.convz.bias, small.convr.bias]),
        )
        self.q_small = small.convq
        self.zr_large = _conv_like(
            large.convz,
            torch.cat([large.convz.weight, large.convr.weight]),
            torch.cat([large.convz.bias, large.convr.bias]),
        )
        self.q_large = large.convq
        self.disp_head = head
        self.mask = block.mask

    def context_part(self, inp: Tensor) -> Tensor:
        """conv0's output share (with its bias) of the context input inp (B×64×h×w)."""
        return self.conv0_inp(inp)

    def forward(
        self, h: Tensor, inp_part: Tensor, lookup: Tensor, disparity: Tensor, att: Tensor, need_mask: bool
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        hidden = self.hidden
        motion = self.encoder(disparity, lookup)  # [m | δ]
        x = torch.relu(self.conv0_motion(motion) + inp_part)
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


def _conv_like(conv: nn.Conv2d, weight: Tensor, bias: Tensor | None) -> nn.Conv2d:
    """A Conv2d with ``conv``'s geometry and the given weight (its in/out channels) and bias."""
    out_ch, in_ch = weight.shape[:2]
    new = nn.Conv2d(
        in_ch * conv.groups,
        out_ch,
        conv.kernel_size,
        conv.stride,
        conv.padding,
        conv.dilation,
        conv.groups,
        bias=bias is not None,
        padding_mode=conv.padding_mode,
    )
    with torch.no_grad():
        new.weight.copy_(weight.detach())
        if bias is not None:
            new.bias.copy_(bias.detach())
    return new.to(weight.device, weight.dtype)


class GraphH(nn.Module):
    """``infer(left, right, iters)`` of a BatchNorm-folded :class:`las2.models.las2_h.LAS2H`, export-friendly.

    ``model`` is referenced, not copied (pass a folded copy). Inputs B×3×H×W RGB 0..255, H and W multiples of
    32; returns (disparity B×1×H×W px, confidence B×1×H×W in [0, 1]) as ``LAS2H.infer``.
    """

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.step = GraphUpdateStep(model.update_block)

    def _lookup(self, geometry: list[Tensor], pairs: list[Tensor], disp: Tensor, columns: Tensor) -> Tensor:
        """B×162×h×w lookup features [geo_0 (g·T + t) | corr_0 (t) | geo_1 | corr_1] around ``disp``."""
        b, _, h, w = disp.shape
        n = b * h * w
        taps = self.model.dx.reshape(1, 1, -1)
        delta = disp.reshape(n, 1, 1)
        x = columns.reshape(n, 1, 1)
        blocks = []
        for level, (geo_volume, pair_volume) in enumerate(zip(geometry, pairs, strict=True)):
            scale = 2**level
            blocks.append(gather_linear(geo_volume, taps + delta / scale).reshape(b, h, w, -1))
            blocks.append(gather_linear(pair_volume, x / scale - delta / scale + taps).reshape(b, h, w, -1))
        return torch.cat(blocks, dim=-1).permute(0, 3, 1, 2)

    @torch.no_grad()
    def infer(self, left: Tensor, right: Tensor, iters: int | None = None) -> tuple[Tensor, Tensor]:
        from las2.deploy.fast_ops import graph_context_upsample, graph_disparity_regression
        from las2.models.confidence import confidence_map
        from las2.models.cost_volume import groupwise_correlation
        from las2.models.las2 import check_input_size
        from las2.models.las2_h import check_iters
        from las2.models.lookup import all_pairs_correlation, column_index, pool_pairs

        m = self.model
        iters = check_iters(m.iters if iters is None else iters)
        check_input_size(left, right)
        left_n, right_n = m.normalize(left), m.normalize(right)
        stem = m.stem_2(left_n)
        feats_l = m.fnet(left_n)
        right_p2 = m.fnet(right_n)[0]
        left_p2 = feats_l[0]
        group_volume = groupwise_correlation(left_p2, right_p2, m.num_disp, m.config.groups)  # B×G×D×h×w
        init_disp, prob = graph_disparity_regression(m.cost_agg(group_volume.mean(dim=1), feats_l))
        confidence = confidence_map(prob, init_disp, left.shape[-2:])
        del prob

        hidden, context = m.cnet(left_p2)
        inp = m.cam(context) * context
        att = m.sam(inp)
        b, g, d, h, w = group_volume.shape
        n = b * h * w
        geometry = [group_volume.permute(0, 3, 4, 1, 2).reshape(n, g, d)]
        pairs = [all_pairs_correlation(left_p2, right_p2).reshape(n, 1, w)]
        for _ in range(1, m.config.levels):
            geometry.append(pool_pairs(geometry[-1]))
            pairs.append(pool_pairs(pairs[-1]))
        columns = column_index(init_disp)
        inp_part = self.step.context_part(inp)
        disp = init_disp
        mask = None
        for step in range(iters):
            lookup = self._lookup(geometry, pairs, disp, columns)
            hidden, mask, delta = self.step(hidden, inp_part, lookup, disp, att, need_mask=step == iters - 1)
            disp = disp + delta
        logits = m.spx_gru(m.spx_2_gru(mask, stem))
        disparity = graph_context_upsample(disp * 4.0, logits)
        return disparity, confidence
