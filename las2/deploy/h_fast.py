"""LAS2-H's CPU-inference components that depend on the oneDNN runtime (no forward of their own).

:meth:`las2.models.las2_h.LAS2H.use_inference_components` swaps these into an inference copy of LAS2-H
(``InferenceOptions(fast_h=True, channels_last=True)``, the ``--optimize`` default) after
:func:`las2.deploy.inference.transform_modules` (BatchNorm folded, GEMM FasterNet blocks, channels-last); the
pass is LAS2H's own forward. The model-maths components it is used with live beside the reference:
:class:`las2.models.lookup.PixelRowEncoding` (per-pixel group-wise volume, pooled-right all-pairs level, lookup
as pixel rows) and :class:`las2.models.update.MergedGateUpdateBlock` (merged GRU gates, hoisted context
convolution), which :class:`FusedUpdateBlock` runs through under autocast.

:class:`FusedUpdateBlock`, a weight transform of :class:`las2.models.update.UpdateBlock`:

- convolutions followed by ReLU / sigmoid / tanh run as one oneDNN primitive with the activation fused
  (:class:`las2.deploy.blocks.ConvAct`, ``torch.ops.mkldnn._convolution_pointwise``), where this torch build has it;
- the two ConvGRUs read the same ``hx``: each GRU's z and r convolutions are one convolution with twice the
  output channels;
- the context input ``inp`` is the same at every iteration: its part of the first GRU convolution is computed
  once per pass (:meth:`FusedUpdateBlock.context`) and added inside the primitive to the part of ``[m | δ]``;
- channel concatenations are written into reused pixel-row buffers: ``[m | δ]``, ``[x | h]`` and then
  ``[x | r ⊙ h]`` (the q-convolutions' input channels are reordered to match), so no ``torch.cat`` copies
  whole volumes at every iteration; GRU updates are single ``lerp`` passes;
- the 162 lookup channels arrive as pixel rows that feed the first 1×1 convolution (a GEMM) without a layout
  copy; the motion encoder's 1×1 convolution over ``[c | e]`` is two GEMMs into one output;
- the mask head runs only when the pass asks for it (the last iteration).

Outputs equal the original model's to float rounding (tested ≤ 1e-3 px against the reference vectors).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from las2.deploy.blocks import ConvAct, as_rows, from_rows
from las2.models.parts import register_part
from las2.models.update import MergedGateUpdateBlock


def _pointwise(conv: nn.Module) -> tuple[Tensor, Tensor]:
    """(C_in × C_out weight, bias) of a biased 1×1 convolution or of its :class:`GemmConv1x1` replacement."""
    if hasattr(conv, "weight_t"):
        weight, bias = conv.weight_t.detach(), conv.bias
    else:
        weight, bias = conv.weight.detach()[:, :, 0, 0].t().contiguous(), conv.bias
    if bias is None:
        raise ValueError("expected a 1×1 convolution with a bias")
    return weight, bias.detach()


def _conv_of(module: nn.Module) -> nn.Conv2d:
    if isinstance(module, nn.Conv2d):
        return module
    raise TypeError(f"expected a Conv2d, got {type(module).__name__}")


def _swap_input_halves(weight: Tensor, first: int) -> Tensor:
    """Reorder a conv weight's input channels from [A (``first`` ch) | B] to [B | A]."""
    return torch.cat([weight[:, first:], weight[:, :first]], dim=1)


@dataclass
class _FusedContext:
    """Per-pass state of :class:`FusedUpdateBlock`: inp's conv0 share and the two reused row buffers."""

    inp_part: Tensor  # B×128×h×w (channels-last), with conv0's bias
    x_rows: Tensor  # (B·h·w)×64 rows [m | δ]
    u_rows: Tensor  # (B·h·w)×192 rows [x | h], then [x | r ⊙ h]
    shape: tuple[int, int, int]  # (B, h, w)


@register_part("h_update_block", "fused")
class FusedUpdateBlock(nn.Module):
    """One LAS2-H refinement step from a trained :class:`las2.models.update.UpdateBlock` (transformed), fused.

    Same contract as the block: ``context = block.context(inp)`` once per pass (inp B×64×h×w), then
    ``forward(h, context, lookup, disparity, att, need_mask)`` → (h', mask μ or None, Δ) per iteration. ``h``
    B×64×h×w, ``lookup`` (B·h·w)×162 pixel rows (:class:`las2.models.lookup.PixelRowVolume`; a B×162×h×w map
    is accepted too), ``disparity`` and ``att`` B×1×h×w. The weights run in their own dtype (float32, or
    bfloat16 after a bf16 weight cast); the lookup is cast to it.

    Under autocast (its GEMMs write into buffers of a fixed dtype) and off the CPU the pass goes through
    :class:`las2.models.update.MergedGateUpdateBlock` built from the same block instead (plain operations,
    autocast applies).
    """

    def __init__(self, block: nn.Module) -> None:
        super().__init__()
        enc, gru, head = block.encoder, block.gru04, block.disp_head
        small, large = gru.small_gru, gru.large_gru
        self.hidden = hidden = int(_pointwise(small.convz)[0].shape[1])
        c1_w, c1_b = _pointwise(enc.convc1)
        self.register_buffer("c1_w", c1_w.clone())
        self.register_buffer("c1_b", c1_b.clone())
        self.convc2 = ConvAct(_conv_of(enc.convc2), "relu")
        self.convd1 = ConvAct(_conv_of(enc.convd1), "relu")
        self.convd2 = ConvAct(_conv_of(enc.convd2), "relu")
        m_w, m_b = _pointwise(enc.conv)  # (128 + 32) × 63, rows in the order [c | e]
        corr_ch = _conv_of(enc.convc2).out_channels
        self.register_buffer("m_w_c", m_w[:corr_ch].contiguous())
        self.register_buffer("m_w_e", m_w[corr_ch:].contiguous())
        self.register_buffer("m_b", m_b.clone())
        # conv0 reads [inp | m | δ]; inp is the same at every iteration, so its part of the convolution
        # (with the bias) is computed once per pass and added to the [m | δ] part inside the primitive.
        conv0 = _conv_of(gru.conv0[0])
        self.inp_ch = inp_ch = conv0.in_channels - _pointwise(enc.conv)[0].shape[1] - 1
        self.conv0_inp = ConvAct(conv0, "none", weight=conv0.weight.detach()[:, :inp_ch])
        self.conv0_motion = ConvAct(conv0, "relu", weight=conv0.weight.detach()[:, inp_ch:], use_bias=False)
        self.conv1 = ConvAct(_conv_of(gru.conv1[0]), "relu")
        # z and r of each GRU read hx: one convolution with 2·hidden outputs ([z | r]).
        (wz, bz), (wr, br) = _pointwise(small.convz), _pointwise(small.convr)
        self.register_buffer("zr_small_w", torch.cat([wz, wr], dim=1).contiguous())
        self.register_buffer("zr_small_b", torch.cat([bz, br]))
        # q reads [r⊙h | x]; the buffer holds [x | r⊙h]: reorder its input channels.
        wq, bq = _pointwise(small.convq)  # (hidden + x) × hidden
        self.register_buffer("q_small_w", torch.cat([wq[hidden:], wq[:hidden]], dim=0).contiguous())
        self.register_buffer("q_small_b", bq.clone())
        convz, convr, convq = _conv_of(large.convz), _conv_of(large.convr), _conv_of(large.convq)
        zr_large_w = torch.cat([convz.weight, convr.weight], dim=0).detach()
        zr_large_b = torch.cat([convz.bias, convr.bias]).detach()
        self.zr_large = ConvAct(convz, "sigmoid", weight=zr_large_w, bias=zr_large_b)
        self.q_large = ConvAct(convq, "tanh", weight=_swap_input_halves(convq.weight.detach(), hidden))
        seq = head.conv
        self.head_in = ConvAct(_conv_of(seq[0]), "relu")
        self.head_blocks = nn.Sequential(seq[2], seq[3])
        self.head_out = seq[4]
        self.mask1 = ConvAct(_conv_of(block.mask[0]), "relu")
        self.mask2 = ConvAct(_conv_of(block.mask[2]), "relu")
        self.compute_dtype = self.conv1.weight.dtype
        self.plain = MergedGateUpdateBlock(block)

    def context(self, inp: Tensor) -> _FusedContext | Tensor:
        """This pass's row buffers and the constant context input's share of the first GRU convolution.

        Under autocast or off the CPU: :meth:`MergedGateUpdateBlock.context` (the pass then runs that block).
        """
        if inp.device.type != "cpu" or torch.is_autocast_enabled(inp.device.type):
            return self.plain.context(inp)
        b, c, h, w = inp.shape
        if c != self.inp_ch:
            raise ValueError(f"inp has {c} channels, the update block expects {self.inp_ch}")
        n = b * h * w
        inp_part = self.conv0_inp(inp.contiguous(memory_format=torch.channels_last))
        x_ch = self.conv0_motion.weight_shape[0]
        x_rows = inp.new_empty(n, self.conv0_motion.weight_shape[1])  # [m | δ]
        u_rows = inp.new_empty(n, x_ch + self.hidden)
        return _FusedContext(inp_part, x_rows, u_rows, (b, h, w))

    def forward(
        self,
        h: Tensor,
        context: _FusedContext | Tensor,
        lookup: Tensor,
        disparity: Tensor,
        att: Tensor,
        need_mask: bool = True,
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        if not isinstance(context, _FusedContext):
            if lookup.dim() == 2:
                lookup = from_rows(lookup, disparity.shape[0], *disparity.shape[-2:])
            return self.plain(h, context, lookup, disparity, att, need_mask)
        lookup_rows = (as_rows(lookup) if lookup.dim() == 4 else lookup).to(self.compute_dtype)
        h = h.contiguous(memory_format=torch.channels_last)
        b, hh, ww = context.shape
        hidden = self.hidden
        # motion encoder: c = ReLU(convc2(ReLU(convc1 F))), e = ReLU(convd2(ReLU(convd1 δ))), m = ReLU(conv[c|e])
        c = torch.addmm(self.c1_b, lookup_rows, self.c1_w).relu_()
        c = self.convc2(from_rows(c, b, hh, ww))
        e = self.convd2(self.convd1(disparity.to(h.dtype, memory_format=torch.channels_last)))
        x_rows = context.x_rows
        torch.addmm(self.m_b, as_rows(c), self.m_w_c, out=x_rows[:, :-1])
        x_rows[:, :-1].addmm_(as_rows(e), self.m_w_e).relu_()
        x_rows[:, -1:].copy_(disparity.reshape(-1, 1))
        x = self.conv0_motion(from_rows(x_rows, b, hh, ww), add=context.inp_part)
        # selective ConvGRU on U = [x | h], then [x | r⊙h]
        u_rows = context.u_rows
        x_ch = u_rows.shape[1] - hidden
        h_rows = as_rows(h)
        u_rows[:, :x_ch].copy_(as_rows(x))
        u_rows[:, x_ch:].copy_(h_rows)
        hx = self.conv1(from_rows(u_rows, b, hh, ww))
        hx_rows = as_rows(hx)
        u_view = from_rows(u_rows, b, hh, ww)
        # 1×1 GRU
        zr = torch.addmm(self.zr_small_b, hx_rows, self.zr_small_w).sigmoid_()
        torch.mul(zr[:, hidden:], h_rows, out=u_rows[:, x_ch:])
        q = torch.addmm(self.q_small_b, u_rows, self.q_small_w).tanh_()
        h_small = torch.lerp(h_rows, q, zr[:, :hidden])  # (1 − z)·h + z·q
        # 3×3 GRU
        zr_large = as_rows(self.zr_large(hx))
        torch.mul(zr_large[:, hidden:], h_rows, out=u_rows[:, x_ch:])
        q_large = as_rows(self.q_large(u_view))
        h_large = torch.lerp(h_rows, q_large, zr_large[:, :hidden])
        h_new = from_rows(torch.lerp(h_large, h_small, att.reshape(-1, 1)), b, hh, ww)  # att·h_s + (1 − att)·h_l
        delta = self.head_out(self.head_blocks(self.head_in(h_new)))
        mask = 0.25 * self.mask2(self.mask1(h_new)) if need_mask else None
        return h_new, mask, delta
