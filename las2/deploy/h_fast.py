"""LAS2-H inference on the CPU with fewer memory passes: the same function as ``LAS2H.forward(test_mode=True)``.

:class:`FastHRunner` is built from a trained :class:`las2.models.las2_h.LAS2H` whose modules
:func:`las2.deploy.inference.transform_modules` has already transformed (BatchNorm folded, GEMM FasterNet
blocks, channels-last). It re-implements the test-mode pass:

- convolutions followed by ReLU / sigmoid / tanh run as one oneDNN primitive with the activation fused
  (:class:`ConvAct`, ``torch.ops.mkldnn._convolution_pointwise``), where this torch build has it;
- the two ConvGRUs read the same ``hx``: each GRU's z and r convolutions are one convolution with twice the
  output channels;
- the context input ``inp`` is the same at every iteration: its part of the first GRU convolution is computed
  once per pass and added inside the primitive to the part of ``[m | δ]``;
- channel concatenations are written into reused pixel-row buffers: ``[m | δ]``, ``[x | h]`` and then
  ``[x | r ⊙ h]`` (the q-convolutions' input channels are reordered to match), so no ``torch.cat`` copies
  whole volumes at every iteration; GRU updates are single ``lerp`` passes;
- the 162 lookup channels are gathered as pixel rows that feed the first 1×1 convolution (a GEMM) without
  a layout copy; the motion encoder's 1×1 convolution over ``[c | e]`` is two GEMMs into one output;
- the group-wise volume is built directly in the per-pixel B×h×w×G×D layout the lookup samples (no permuted
  copy), and its group mean is already the channels-last aggregation input;
- the pooled all-pairs level is ``left · pool(right)`` (pairs of right columns averaged before the
  product), equal in exact arithmetic to pooling the full-resolution all-pairs volume;
- the mask head and the upsampling run for the last iteration only.

Outputs equal the original model's to float rounding (tested ≤ 1e-3 px against the reference vectors).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from las2.deploy.blocks import as_rows, from_rows

_ACTIVATIONS = {"relu": torch.relu, "sigmoid": torch.sigmoid, "tanh": torch.tanh, "none": lambda x: x}


def fused_conv_available() -> bool:
    """Whether this torch build has oneDNN's convolution with a fused pointwise activation."""
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


class ConvAct(nn.Module):
    """act(conv(x)) for a trained ``nn.Conv2d`` (zero padding), ``act`` one of relu, sigmoid, tanh, none.

    On the CPU, outside autocast and for float32/bfloat16 input, the activation is fused into the oneDNN
    convolution; otherwise it is a plain convolution then the activation. ``weight`` may be given to replace
    the convolution's (e.g. with reordered input channels), ``bias`` its bias, ``use_bias=False`` drops it.
    Input/output B×C×H×W (channels-last preferred).
    """

    def __init__(
        self,
        conv: nn.Conv2d,
        act: str = "none",
        weight: Tensor | None = None,
        bias: Tensor | None = None,
        use_bias: bool = True,
    ) -> None:
        super().__init__()
        if act not in _ACTIVATIONS:
            raise ValueError(f"act must be one of {sorted(_ACTIVATIONS)}, got {act!r}")
        if conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise ValueError("ConvAct needs a zero-padded Conv2d with numeric padding")
        self.act = act
        w = (conv.weight if weight is None else weight).detach().clone()
        b = (conv.bias if bias is None else bias) if use_bias else None
        self.register_buffer("weight", w.contiguous())  # plain layout: measured faster for the fused primitive
        self.register_buffer("bias", None if b is None else b.detach().clone())
        self.padding = list(conv.padding)
        self.stride = list(conv.stride)
        self.dilation = list(conv.dilation)
        self.groups = int(conv.groups)
        self.fused = fused_conv_available()

    def forward(self, x: Tensor, add: Tensor | None = None) -> Tensor:
        """act(conv(x) + add); ``add`` (optional) has the output's shape."""
        weight = self.weight.to(x.dtype)
        bias = None if self.bias is None else self.bias.to(x.dtype)
        if (
            self.fused
            and x.device.type == "cpu"
            and x.dtype in (torch.float32, torch.bfloat16)
            and not torch.is_autocast_enabled("cpu")
            and not torch.is_grad_enabled()
        ):
            args = (weight, bias, self.padding, self.stride, self.dilation, self.groups)
            if add is None:
                return torch.ops.mkldnn._convolution_pointwise(x, *args, self.act, [], "")
            if self.act == "relu":  # oneDNN fuses add then ReLU (other activations after an add are not fused)
                return torch.ops.mkldnn._convolution_pointwise.binary(x, add, *args, "add", None, "relu", [], "")
        y = F.conv2d(x, weight, bias, self.stride, self.padding, self.dilation, self.groups)
        if add is not None:
            y = y + add
        return _ACTIVATIONS[self.act](y)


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


class FastUpdateStep(nn.Module):
    """One LAS2-H refinement step from a trained :class:`las2.models.update.UpdateBlock` (transformed).

    ``forward(h, lookup_rows, disparity, att, need_mask)`` → (h', mask μ or None, Δ). ``h`` B×64×h×w
    (channels-last), ``lookup_rows`` (B·h·w)×162 pixel rows, ``disparity`` B×1×h×w, ``att`` B×1×h×w.
    Call :meth:`start` with the context input ``inp`` (B×64×h×w) once per pass first.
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
        self._x_rows: Tensor | None = None
        self._u_rows: Tensor | None = None

    def start(self, inp: Tensor) -> None:
        """Allocate this pass's row buffers and convolve the constant context input ``inp`` once."""
        b, c, h, w = inp.shape
        if c != self.inp_ch:
            raise ValueError(f"inp has {c} channels, the update block expects {self.inp_ch}")
        n = b * h * w
        self._shape = (b, h, w)
        self._inp_part = self.conv0_inp(inp.contiguous(memory_format=torch.channels_last))
        x_ch = self.conv0_motion.weight.shape[0]
        self._x_rows = inp.new_empty(n, self.conv0_motion.weight.shape[1])  # [m | δ]
        self._u_rows = inp.new_empty(n, x_ch + self.hidden)

    def forward(
        self, h: Tensor, lookup_rows: Tensor, disparity: Tensor, att: Tensor, need_mask: bool
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        if self._x_rows is None or self._u_rows is None:
            raise RuntimeError("call start(inp) before the first step")
        b, hh, ww = self._shape
        hidden = self.hidden
        # motion encoder: c = ReLU(convc2(ReLU(convc1 F))), e = ReLU(convd2(ReLU(convd1 δ))), m = ReLU(conv[c|e])
        c = torch.addmm(self.c1_b, lookup_rows, self.c1_w).relu_()
        c = self.convc2(from_rows(c, b, hh, ww))
        e = self.convd2(self.convd1(disparity.to(h.dtype, memory_format=torch.channels_last)))
        x_rows = self._x_rows
        torch.addmm(self.m_b, as_rows(c), self.m_w_c, out=x_rows[:, :-1])
        x_rows[:, :-1].addmm_(as_rows(e), self.m_w_e).relu_()
        x_rows[:, -1:].copy_(disparity.reshape(-1, 1))
        x = self.conv0_motion(from_rows(x_rows, b, hh, ww), add=self._inp_part)
        # selective ConvGRU on U = [x | h], then [x | r⊙h]
        u_rows = self._u_rows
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


def groupwise_volume_pixels(left: Tensor, right: Tensor, num_disp: int, num_groups: int) -> Tensor:
    """The group-wise correlation volume laid out per pixel: B×h×w×G×D (D last).

    V[b, y, x, g, d] = mean_{c in group g} left[b, c, y, x] · right[b, c, y, x − d] for x ≥ d, else 0 — the
    values of :func:`las2.models.cost_volume.groupwise_correlation` (B×G×D×h×w) in the layout the lookup reads
    (``V.reshape(B·h·w, G, 1, D)`` is a view) and whose mean over G is the aggregation input in channels-last
    layout. Inputs B×C×h×w, fastest channels-last (then B×h×w×C is a view).
    """
    b, c, h, w = left.shape
    per_group = c // num_groups
    left_px, right_px = left.permute(0, 2, 3, 1), right.permute(0, 2, 3, 1)  # B×h×w×C
    volume = left.new_zeros(b, h, w, num_groups, num_disp)
    for d in range(min(num_disp, w)):
        product = left_px[:, :, d:] * right_px[:, :, : w - d]
        volume[:, :, d:, :, d] = product.view(b, h, w - d, num_groups, per_group).mean(dim=-1)
    return volume


class FastHRunner(nn.Module):
    """Test-mode LAS2-H pass on transformed modules: ``run(left, right, iters)`` →
    (full-res disparity B×1×H×W px, initial quarter disparity B×1×h×w, its softmax B×D×h×w).

    ``model``: a :class:`las2.models.las2_h.LAS2H` after :func:`las2.deploy.inference.transform_modules`
    (it is referenced, not copied).
    """

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.step = FastUpdateStep(model.update_block)
        # float32, or bfloat16 when transform_modules cast the weights (precision="bf16"); the disparity,
        # the lookup volumes and the final upsampling stay float32.
        self.compute_dtype = model.update_block.gru04.conv1[0].weight.dtype

    def _lookup_rows(self, geometry: list[Tensor], pairs: list[Tensor], disp: Tensor, columns: Tensor) -> Tensor:
        """(B·h·w)×162 rows [geo_0 (g·T + t) | corr_0 (t) | geo_1 | corr_1] sampled around ``disp``."""
        from las2.models.lookup import _sample

        taps = self.model.dx
        n = disp.numel()
        delta = disp.reshape(n, 1, 1, 1)
        x = columns.reshape(n, 1, 1, 1)
        blocks = []
        for level, (geo_volume, pair_volume) in enumerate(zip(geometry, pairs, strict=True)):
            scale = 2**level
            blocks.append(_sample(geo_volume, taps + delta / scale).reshape(n, -1))
            blocks.append(_sample(pair_volume, x / scale - delta / scale + taps).reshape(n, -1))
        return torch.cat(blocks, dim=1)

    @torch.no_grad()
    def run(self, left: Tensor, right: Tensor, iters: int) -> tuple[Tensor, Tensor, Tensor]:
        from las2.deploy.fast_ops import softmax_context_upsample
        from las2.models.las2 import check_input_size
        from las2.models.lookup import all_pairs_correlation, column_index, pool_pairs
        from las2.models.upsampling import disparity_regression

        m = self.model
        check_input_size(left, right)
        cl = torch.channels_last
        dtype = self.compute_dtype
        left_n = m.normalize(left).to(dtype, memory_format=cl)
        right_n = m.normalize(right).to(dtype, memory_format=cl)
        stem = m.stem_2(left_n)
        feats_l = m.fnet(left_n)
        right_p2 = m.fnet(right_n)[0]
        del right_n
        left_p2 = feats_l[0]
        # The volumes the lookup samples stay float32 (bf16 precision: the features are cast for them).
        left_p2_f, right_p2_f = left_p2.float(), right_p2.float()
        volume = groupwise_volume_pixels(left_p2_f, right_p2_f, m.num_disp, m.config.groups)  # B×h×w×G×D
        b, h, w, g, d = volume.shape
        n = b * h * w
        cost = volume.mean(dim=3).permute(0, 3, 1, 2).to(dtype)  # B×D×h×w, channels-last
        init_disp, prob = disparity_regression(m.cost_agg(cost, feats_l).float().contiguous())
        del cost

        hidden, context = m.cnet(left_p2)
        inp = m.cam(context) * context
        att = m.sam(inp)
        geometry = [volume.view(n, g, 1, d)]
        del volume
        # all-pairs levels: A_l = left · pool^l(right) / C, as N×1×1×(w / 2^l) arrays per pixel
        right_levels = [right_p2_f]
        for _ in range(1, m.config.levels):
            geometry.append(pool_pairs(geometry[-1]))
            right_levels.append(pool_pairs(right_levels[-1]))
        pairs = [all_pairs_correlation(left_p2_f, r).reshape(n, 1, 1, -1) for r in right_levels]
        del right_levels, right_p2, right_p2_f, left_p2_f, feats_l
        columns = column_index(init_disp)
        self.step.start(inp.contiguous(memory_format=cl))
        hidden = hidden.contiguous(memory_format=cl)
        disp = init_disp
        mask = None
        for step in range(iters):
            rows = self._lookup_rows(geometry, pairs, disp, columns).to(dtype)
            hidden, mask, delta = self.step(hidden, rows, disp, att, need_mask=step == iters - 1)
            disp = disp + delta
        logits = m.spx_gru(m.spx_2_gru(mask, stem))
        return softmax_context_upsample(disp * 4.0, logits), init_disp, prob
