"""The inference-only blocks equal their model counterparts (float rounding only).

The fast and export variants of the S/M/L functional steps are model components, tested beside their
references in ``tests/models/test_cost_volume.py`` and ``tests/models/test_upsampling.py``."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from las2.deploy.blocks import (
    ConvAct,
    ConvTransposeAct,
    FastInstanceNorm,
    GemmConv1x1,
    GemmFasterNetBlock,
    OneDNNFasterNetBlock,
    OneDNNImageNormalizer,
    OneDNNStripAttention,
    PhaseConvTranspose,
    Workspace,
    fused_conv_available,
    onednn_fusion_available,
    onednn_normalize_available,
)
from las2.deploy.inference import (
    InferenceOptions,
    fuse_conv_activations,
    fuse_transposed_convs,
    optimize_for_inference,
)
from las2.models.layers import FasterNetBlock, instance_norm

CL = torch.channels_last


@pytest.mark.parametrize("dim,ratio", [(48, 4.0), (40, 2.0), (96, 8.0)])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("workspace", [None, Workspace()], ids=["plain", "workspace"])
@pytest.mark.parametrize("chunk", [None, 500], ids=["whole", "chunks"])
def test_gemm_fasternet_block_matches_block(dim, ratio, channels_last, workspace, chunk, randomize_bn):
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(dim, ratio)).eval()
    fast = GemmFasterNetBlock(block, workspace, min_workspace_elements=0, chunk_elements=chunk)
    for shape in [(2, dim, 6, 10), (1, dim, 3, 4)]:  # the workspace is reused across sizes
        x = torch.randn(shape)
        expected = block(x)
        xin = x.contiguous(memory_format=CL) if channels_last else x
        with torch.inference_mode():
            out = fast(xin)
        torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("mode", ["grad", "autocast"])
def test_gemm_fasternet_block_out_of_place_paths(mode, randomize_bn):
    # with gradients, or under autocast, the block runs out of place (autocast casting each GEMM)
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(40, 2.0)).eval()
    fast = GemmFasterNetBlock(block, Workspace(), min_workspace_elements=0, chunk_elements=64)
    x = torch.randn(1, 40, 6, 10).contiguous(memory_format=CL)
    expected = block(x)
    if mode == "grad":
        torch.testing.assert_close(fast(x), expected, rtol=1e-5, atol=1e-5)
    else:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            out = fast(x)
        assert out.dtype == torch.bfloat16
        torch.testing.assert_close(out.float(), expected, rtol=0.05, atol=0.05)


def test_gemm_block_runs_large_maps_in_workspace_chunks(randomize_bn):
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(16, 2.0)).eval()  # 32 hidden channels
    workspace = Workspace()
    fast = GemmFasterNetBlock(block, workspace, min_workspace_elements=1000, chunk_elements=320)
    x = torch.randn(1, 16, 10, 20)  # 200 rows × 32 = 6400 hidden values: above the workspace minimum
    with torch.inference_mode():
        out = fast(x.contiguous(memory_format=CL))
    torch.testing.assert_close(out, block(x), rtol=1e-5, atol=1e-5)
    buffers = workspace._local.__dict__["buffers"]
    assert buffers[("hidden", torch.float32, x.device)].numel() == 320  # ten rows per chunk, not 200


def test_chunk_rows_splits_evenly():
    from las2.deploy.blocks import chunk_rows

    assert chunk_rows(100, 10, None) == 100 and chunk_rows(100, 10, 1000) == 100
    assert chunk_rows(100, 10, 400) == 34  # three chunks: 34 + 34 + 32 rows
    assert chunk_rows(29952, 192, 1 << 20) * 192 <= 1 << 20
    assert chunk_rows(5, 10**6, 1) == 1


def test_workspace_deepcopy_starts_empty():
    import copy

    ws = Workspace()
    ws.get("hidden", 4, 4, torch.zeros(1))
    assert copy.deepcopy(ws)._local.__dict__.get("buffers") is None


def test_gemm_block_rejects_tanh_gelu():
    block = FasterNetBlock(16, 2.0).eval()
    block.mlp[2] = nn.GELU(approximate="tanh")
    with pytest.raises(ValueError, match="GELU"):
        GemmFasterNetBlock(block)


@pytest.mark.parametrize("batch", [1, 2], ids=["one-image", "two-images"])
@pytest.mark.parametrize("channels_last", [False, True])
def test_fast_instance_norm_matches(channels_last, batch):
    torch.manual_seed(0)
    x = torch.randn(batch, 5, 7, 9) * 3 + 1
    x[:, 2] += 40.0  # a channel whose mean dwarfs its spread
    expected = instance_norm(5)(x)
    xin = x.contiguous(memory_format=CL) if channels_last else x
    with torch.no_grad():
        out = FastInstanceNorm(1e-5)(xin)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    assert out.is_contiguous(memory_format=CL) == channels_last


def test_fast_instance_norm_bf16_one_image_close_to_fp32():
    torch.manual_seed(0)
    x = (torch.randn(1, 40, 24, 78) * 3 + 1).contiguous(memory_format=CL)
    with torch.no_grad():
        out = FastInstanceNorm(1e-5)(x.bfloat16())
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), instance_norm(40)(x), rtol=0.02, atol=0.05)


@pytest.mark.parametrize("fused", [True, False], ids=["onednn", "plain"])
@pytest.mark.parametrize("dim,ratio", [(48, 4.0), (40, 2.0)])
@pytest.mark.parametrize("chunk", [None, 2000], ids=["whole", "chunks"])
def test_onednn_fasternet_block_matches_block(dim, ratio, fused, chunk, randomize_bn):
    if fused and not onednn_fusion_available():
        pytest.skip("this torch build has no oneDNN inner product with fused epilogues")
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(dim, ratio)).eval()
    fast = OneDNNFasterNetBlock(block, chunk_elements=chunk)
    fast.fused = fused
    x = torch.randn(2, dim, 6, 10)
    expected = block(x)
    with torch.inference_mode():
        out = fast(x.contiguous(memory_format=CL))
    torch.testing.assert_close(out, expected, rtol=1e-4, atol=1e-4)
    assert out.is_contiguous(memory_format=CL)
    with torch.inference_mode():
        low = fast.bfloat16()(x.bfloat16().contiguous(memory_format=CL))
    assert low.dtype == torch.bfloat16
    scale = expected.abs().max().item()
    assert (low.float() - expected).abs().max().item() <= 0.03 * scale


@pytest.mark.parametrize("fused", [True, False], ids=["onednn", "plain"])
@pytest.mark.parametrize("gemm_1x1", [True, False], ids=["gemm-1x1", "conv-1x1"])
def test_onednn_strip_attention_matches_attention(fused, gemm_1x1):
    if fused and not onednn_fusion_available():
        pytest.skip("this torch build has no oneDNN fused primitives")
    from las2.models.aggregation import StripAttention

    torch.manual_seed(0)
    attention = StripAttention(24, 16).eval()
    for p in attention.parameters():
        torch.nn.init.normal_(p, std=0.3)
    cost, guide = torch.randn(2, 24, 30, 34), torch.randn(2, 16, 30, 34)
    with torch.no_grad():
        expected = attention(cost, guide)
        work = copy.deepcopy(attention).to(memory_format=CL)
        if gemm_1x1:
            work.conv0, work.conv3 = GemmConv1x1(work.conv0), GemmConv1x1(work.conv3)
        fast = OneDNNStripAttention(work)
        fast.fused = fused
        out = fast(cost.contiguous(memory_format=CL), guide.contiguous(memory_format=CL))
        torch.testing.assert_close(out, expected, rtol=1e-4, atol=1e-4)
        low = copy.deepcopy(fast).bfloat16()(
            cost.bfloat16().contiguous(memory_format=CL), guide.bfloat16().contiguous(memory_format=CL)
        )
    assert low.dtype == torch.bfloat16
    assert (low.float() - expected).abs().max().item() <= 0.03 * expected.abs().max().item()


@pytest.mark.parametrize("act", ["relu", "leaky_relu", "sigmoid", "tanh", "none"])
@pytest.mark.parametrize("fused", [True, False])
def test_conv_act_matches_conv_then_activation(act, fused):
    if fused and not fused_conv_available():
        pytest.skip("this torch build has no oneDNN fused convolution")
    torch.manual_seed(0)
    conv = nn.Conv2d(12, 8, 3, 1, 1)
    module = ConvAct(conv, act, negative_slope=0.2)
    module.fused = fused
    x = torch.randn(2, 12, 9, 14).contiguous(memory_format=torch.channels_last)
    add = torch.randn(2, 8, 9, 14)
    ref_fn = {
        "relu": torch.relu,
        "leaky_relu": lambda t: torch.nn.functional.leaky_relu(t, 0.2),
        "sigmoid": torch.sigmoid,
        "tanh": torch.tanh,
        "none": lambda t: t,
    }[act]
    with torch.no_grad():
        torch.testing.assert_close(module(x), ref_fn(conv(x)), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(module(x, add=add), ref_fn(conv(x) + add), atol=1e-5, rtol=1e-5)
    no_bias = ConvAct(conv, act, use_bias=False, negative_slope=0.2)
    with torch.no_grad():
        torch.testing.assert_close(no_bias(x), ref_fn(conv(x) - conv.bias.view(1, -1, 1, 1)), atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError):
        ConvAct(conv, "gelu")


def test_fuse_conv_activations_keeps_the_function():
    torch.manual_seed(0)
    model = nn.Sequential(
        nn.Sequential(nn.Conv2d(3, 8, 3, 1, 1), nn.Identity(), nn.LeakyReLU(0.2, inplace=True)),
        nn.Sequential(nn.Conv2d(8, 8, 3, 1, 1), nn.ReLU()),
        nn.Sequential(nn.Conv2d(8, 8, 3, 1, 1, padding_mode="replicate"), nn.ReLU()),  # not zero-padded: kept
        nn.Sequential(nn.Conv2d(8, 4, 3, 1, 1), nn.InstanceNorm2d(4), nn.ReLU()),  # norm in between: kept
    ).eval()
    x = torch.randn(1, 3, 10, 12)
    with torch.no_grad():
        expected = model(x)
        assert fuse_conv_activations(model) == 2
        torch.testing.assert_close(model(x), expected, atol=1e-5, rtol=1e-5)
    kinds = [[type(m).__name__ for m in seq] for seq in model]
    assert kinds[0] == ["ConvAct", "Identity", "Identity"] and kinds[1] == ["ConvAct", "Identity"]
    assert kinds[2] == ["Conv2d", "ReLU"] and kinds[3] == ["Conv2d", "InstanceNorm2d", "ReLU"]
    assert model[0][0].act == "leaky_relu" and model[0][0].scalars == [0.2]


def test_bf16_takes_the_plain_path_where_onednn_has_no_bf16(monkeypatch, randomize_bn):
    """On a CPU whose oneDNN cannot make bf16 primitives (AVX2 only: creating one fails), the blocks of the bf16
    fast path run their plain form: same function, the convolution weight left unblocked."""
    from las2.deploy import blocks

    monkeypatch.setattr(blocks, "onednn_bf16_available", lambda: False)
    torch.manual_seed(0)
    conv = nn.Conv2d(8, 8, 3, 1, 1)
    module = ConvAct(conv, "relu").bfloat16()
    fasternet = randomize_bn(FasterNetBlock(48, 2.0)).eval()
    fast_block = OneDNNFasterNetBlock(fasternet).bfloat16()
    x = torch.randn(1, 8, 9, 14).contiguous(memory_format=CL)
    features = torch.randn(1, 48, 6, 10).contiguous(memory_format=CL)
    with torch.no_grad():
        low = module(x.bfloat16())
        assert module.weight.shape == (8, 8, 3, 3) and module._blocked is None  # never blocked for oneDNN
        torch.testing.assert_close(low.float(), torch.relu(conv(x)), atol=0.05, rtol=0.02)
        expected = fasternet(features)
        out = fast_block(features.bfloat16())
    assert out.dtype == torch.bfloat16
    assert (out.float() - expected).abs().max().item() <= 0.03 * expected.abs().max().item()


def test_blocked_weight_is_the_one_copy_and_follows_the_weight():
    """After the first fused call the conv keeps only oneDNN's blocked weight; the plain weight comes back
    exactly for state_dict, deepcopy, dtype moves and the plain path, and a new weight is blocked again."""
    if not fused_conv_available():
        pytest.skip("this torch build has no oneDNN fused convolution")
    torch.manual_seed(0)
    conv = nn.Conv2d(8, 8, 3, 1, 1)
    module = ConvAct(conv, "relu")
    x = torch.randn(1, 8, 9, 14).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        expected = torch.relu(conv(x))
        torch.testing.assert_close(module(x), expected, atol=1e-5, rtol=1e-5)
        assert module.weight.numel() == 0 and module.weight_shape == (8, 8, 3, 3)  # released: one copy
        assert torch.equal(module.plain_weight(), conv.weight)
        assert torch.equal(module.state_dict()["weight"], conv.weight)
        twin = copy.deepcopy(module)
        assert torch.equal(twin.weight, conv.weight)  # the copy holds the plain weight until its first call
        torch.testing.assert_close(twin(x), expected, atol=1e-5, rtol=1e-5)
        other_size = torch.randn(2, 8, 5, 7).contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(module(other_size), torch.relu(conv(other_size)), atol=1e-5, rtol=1e-5)
        other = nn.Conv2d(8, 8, 3, 1, 1)
        module.load_state_dict({"weight": other.weight.detach(), "bias": other.bias.detach()})
        torch.testing.assert_close(module(x), torch.relu(other(x)), atol=1e-5, rtol=1e-5)
        low = copy.deepcopy(module).bfloat16()
        assert low.weight.dtype == torch.bfloat16 and low.weight.shape == (8, 8, 3, 3)
        torch.testing.assert_close(low(x.bfloat16()).float(), torch.relu(other(x)), atol=0.05, rtol=0.02)
    torch.testing.assert_close(module(x), torch.relu(other(x)), atol=1e-5, rtol=1e-5)  # grad mode: plain path
    transposed = ConvTransposeAct(nn.ConvTranspose2d(8, 4, 4, 2, 1), "leaky_relu", negative_slope=0.2)
    with torch.no_grad():
        first = transposed(x)
        assert transposed.weight.numel() == 0
        torch.testing.assert_close(copy.deepcopy(transposed)(x), first, atol=1e-5, rtol=1e-5)
        grouped_conv = nn.ConvTranspose2d(8, 8, 4, 2, 1, groups=2)
        grouped = ConvTransposeAct(grouped_conv)  # a blocked layout to_dense does not invert: both copies kept
        torch.testing.assert_close(grouped(x), grouped_conv(x), atol=1e-5, rtol=1e-5)
        blocked = grouped.blocked_weight(x.shape)
        torch.testing.assert_close(grouped(x), grouped_conv(x), atol=1e-5, rtol=1e-5)
        assert grouped.weight.shape == (8, 4, 4, 4) and grouped.blocked_weight(x.shape) is blocked
        replacement = nn.ConvTranspose2d(8, 8, 4, 2, 1, groups=2)
        grouped.weight = replacement.weight.detach().clone()  # a new kept weight: blocked again
        grouped.bias = replacement.bias.detach().clone()
        torch.testing.assert_close(grouped(x), replacement(x), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("act", ["relu", "leaky_relu", "none"])
@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("geometry", [(4, 2, 1, 0), (3, 2, 1, 1)])  # kernel, stride, padding, output padding
def test_conv_transpose_act_matches_conv_transpose_then_activation(act, fused, geometry):
    if fused and not fused_conv_available():
        pytest.skip("this torch build has no oneDNN fused convolution")
    kernel, stride, padding, output_padding = geometry
    torch.manual_seed(0)
    conv = nn.ConvTranspose2d(12, 8, kernel, stride, padding, output_padding=output_padding)
    module = ConvTransposeAct(conv, act, negative_slope=0.2)
    module.fused = fused
    ref_fn = {"relu": torch.relu, "leaky_relu": lambda t: F.leaky_relu(t, 0.2), "none": lambda t: t}[act]
    x = torch.randn(2, 12, 9, 14).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        expected = ref_fn(conv(x))
        torch.testing.assert_close(module(x), expected, atol=1e-5, rtol=1e-5)
        low = module(x.bfloat16())
    assert low.dtype == torch.bfloat16 and low.shape == expected.shape
    torch.testing.assert_close(low.float(), expected, atol=0.05, rtol=0.02)
    torch.testing.assert_close(module(x), expected, atol=1e-5, rtol=1e-5)  # with gradients: the plain path
    with pytest.raises(ValueError):
        ConvTransposeAct(conv, "gelu")


def test_fuse_transposed_convs_keeps_the_function():
    torch.manual_seed(0)

    class Head(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.up = nn.Sequential(nn.ConvTranspose2d(3, 8, 4, 2, 1), nn.Identity(), nn.LeakyReLU(0.2))
            self.mid = nn.Sequential(nn.ConvTranspose2d(8, 8, 3, 2, 1, output_padding=1), nn.BatchNorm2d(8))
            self.last = nn.ConvTranspose2d(8, 4, 4, 2, 1)  # outside a Sequential: alone

        def forward(self, x):
            return self.last(torch.relu(self.mid(self.up(x))))

    model = Head().eval()
    x = torch.randn(1, 3, 5, 7)
    with torch.no_grad():
        expected = model(x)
        assert fuse_transposed_convs(model) == 3
        torch.testing.assert_close(model(x), expected, atol=1e-5, rtol=1e-5)
    assert [type(m).__name__ for m in model.up] == ["ConvTransposeAct", "Identity", "Identity"]
    assert model.up[0].act == "leaky_relu" and model.up[0].scalars == [0.2]
    assert model.mid[0].act == "none" and isinstance(model.mid[1], nn.BatchNorm2d)
    assert isinstance(model.last, ConvTransposeAct) and model.last.act == "none"


@pytest.mark.parametrize("cin,cout,bias", [(16, 9, False), (32, 9, True), (5, 15, True)])
@pytest.mark.parametrize("channels_last", [False, True])
def test_phase_conv_transpose_matches_conv_transpose(cin, cout, bias, channels_last):
    torch.manual_seed(0)
    conv = nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=bias)
    module = PhaseConvTranspose(conv)
    assert module.weight.shape == (4 * cout, cin, 2, 2)
    for shape in [(2, cin, 7, 11), (1, cin, 1, 1)]:
        x = torch.randn(shape)
        if channels_last:
            x = x.contiguous(memory_format=CL)
        with torch.inference_mode():
            out = module(x)
        torch.testing.assert_close(out, conv(x), atol=1e-5, rtol=1e-5)
        assert out.is_contiguous(memory_format=CL if channels_last and shape[-1] > 1 else torch.contiguous_format)


@pytest.mark.parametrize(
    "conv",
    [
        nn.ConvTranspose2d(8, 4, 3, 2, 1, output_padding=1),
        nn.ConvTranspose2d(8, 4, 4, 1, 1),
        nn.ConvTranspose2d(8, 4, 4, 2, 1, groups=2),
        nn.Conv2d(8, 4, 4, 2, 1),
    ],
    ids=["kernel-3", "stride-1", "groups", "not-transposed"],
)
def test_phase_conv_transpose_rejects_other_geometries(conv):
    with pytest.raises(ValueError, match="kernel 4, stride 2"):
        PhaseConvTranspose(conv)


@pytest.mark.parametrize(
    "options,replaced",
    [
        (InferenceOptions(phase_deconv=True), 1),
        (InferenceOptions(), 0),
        (InferenceOptions(precision="bf16", phase_deconv=True), 0),
    ],
    ids=["on", "default-off", "bf16"],
)
def test_phase_deconv_replaces_few_channel_upsampling_only(options, replaced, model_s):
    fast = optimize_for_inference(model_s, options)
    phases = [name for name, m in fast.model.named_modules() if isinstance(m, PhaseConvTranspose)]
    assert fast.counts["phase_deconvs"] == replaced
    assert phases == (["refine_3.block.0"] if replaced else [])  # the 16 → 9 logits; 16-channel ones stay


@pytest.mark.parametrize("precision,onednn", [("bf16", True), ("bf16", False), ("fp32", True)])
def test_onednn_fusion_applies_to_bf16_only(precision, onednn, model_s):
    if not onednn_fusion_available():
        pytest.skip("this torch build has no oneDNN fused primitives")
    fast = optimize_for_inference(model_s, InferenceOptions(precision=precision, onednn_fusion=onednn))
    blocks = [type(m) for m in fast.modules() if isinstance(m, (OneDNNFasterNetBlock, GemmFasterNetBlock))]
    fused = precision == "bf16" and onednn
    assert set(blocks) == ({OneDNNFasterNetBlock} if fused else {GemmFasterNetBlock})
    assert fast.counts["onednn_blocks"] == (len(blocks) if fused else 0)
    assert (fast.counts["conv_activations"] > 0) == fused
    assert fast.counts["strip_attentions"] == (3 if fused else 0)
    assert fast.counts["transposed_convs"] == (7 if fused else 0)
    assert any(isinstance(m, ConvAct) for m in fast.modules()) == fused
    assert any(isinstance(m, nn.ConvTranspose2d) for m in fast.modules()) != fused
    assert (fast.counts["packed_convs"] > 0) == fused
    assert any(type(m) is nn.Conv2d for m in fast.modules()) != fused
    normalizer = type(fast.model.normalize)
    assert (normalizer is OneDNNImageNormalizer) == (fused and onednn_normalize_available())
    assert fast.counts["onednn_normalizers"] == (1 if normalizer is OneDNNImageNormalizer else 0)


@pytest.mark.skipif(not onednn_normalize_available(), reason="this torch build has no oneDNN quantised convolution")
@pytest.mark.parametrize("rounded_statistics", [False, True], ids=["imagenet", "bf16-rounded"])
def test_onednn_normalizer_matches_the_fused_normalizer(rounded_statistics):
    """Every uint8 value in every channel: the one-call oneDNN normalisation equals ``normalize_image`` in
    bf16, except where oneDNN's single rounding of x·scale + shift differs from torch's two (one bf16 step, at
    values that nearly cancel); float images, float32 output and gradients take the normaliser's own path."""
    from las2.deploy.blocks import normalize_uint8_onednn
    from las2.models.las2 import ImageNormalizer, normalize_image

    normalizer = ImageNormalizer()
    if rounded_statistics:  # what the bf16 model holds after its cast
        normalizer.image_mean.copy_(normalizer.image_mean.bfloat16().float())
        normalizer.image_std.copy_(normalizer.image_std.bfloat16().float())
    mean, std = normalizer.image_mean, normalizer.image_std
    image = torch.arange(256, dtype=torch.uint8).view(1, 1, 8, 32).expand(2, 3, 8, 32).contiguous()
    fast = normalize_uint8_onednn(image, mean, std)
    expected = normalize_image(image, mean, std, torch.bfloat16, True)
    assert fast.dtype == torch.bfloat16 and fast.is_contiguous(memory_format=CL)
    assert (fast != expected).sum() <= 2 * 3  # at most one value per channel and image
    torch.testing.assert_close(fast.float(), expected.float(), rtol=2**-8, atol=1e-5)
    torch.testing.assert_close(normalize_uint8_onednn(image.contiguous(memory_format=CL), mean, std), fast)

    normalizer.fused, normalizer.output_dtype, normalizer.channels_last = True, torch.bfloat16, True
    module = OneDNNImageNormalizer(normalizer)
    with torch.no_grad():
        assert torch.equal(module(image), fast)
        assert torch.equal(module(image.float()), normalizer(image.float()))  # float input: the fused path
        module.channels_last = False
        assert module(image).is_contiguous() and torch.equal(module(image), fast)
        module.output_dtype = None
        assert torch.equal(module(image), normalize_image(image, mean, std, torch.float32, False))  # float32
    module.output_dtype = torch.bfloat16
    assert torch.equal(module(image), normalizer(image))  # gradients enabled: the normaliser's path


def _gemm_blocks(module: nn.Module) -> nn.Module:
    from las2.deploy.inference import _is_fasternet_block, _replace_modules

    _replace_modules(module, _is_fasternet_block, lambda b: GemmFasterNetBlock(b, Workspace(), chunk_elements=64))
    return module


def test_gemm_block_overwriting_its_input_returns_that_memory(randomize_bn):
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(16, 2.0)).eval()
    fast = GemmFasterNetBlock(block, Workspace(), min_workspace_elements=0, chunk_elements=64, overwrite_input=True)
    x = torch.randn(1, 16, 6, 10)
    expected = block(x)
    with torch.inference_mode():
        for layout in (torch.contiguous_format, CL):
            temporary = x.clone(memory_format=layout)
            out = fast(temporary)
            torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
            assert out.data_ptr() == temporary.data_ptr()  # the residual sum was written into the input
            torch.testing.assert_close(temporary, out)


def test_mark_input_overwrites_only_marks_temporaries(randomize_bn):
    from las2.deploy.inference import mark_input_overwrites
    from las2.models.backbone import FasterNetStage
    from las2.models.layers import FasterNetResidual

    torch.manual_seed(0)
    model = nn.ModuleDict(
        {
            "chain": nn.Sequential(*[FasterNetBlock(16, 2.0) for _ in range(3)]),
            "projected": FasterNetResidual(8, 16, stride=2, mlp_ratio=2.0),
            "bare": FasterNetResidual(16, 16, mlp_ratio=2.0),
            "stage": FasterNetStage(8, 16, 2, 2.0, downsample=True),
            "first_stage": FasterNetStage(16, 16, 2, 2.0, downsample=False),
            "after_identity": nn.Sequential(nn.Identity(), FasterNetBlock(16, 2.0)),
        }
    )
    randomize_bn(model).eval()
    inputs = {"chain": 16, "projected": 8, "bare": 16, "stage": 8, "first_stage": 16, "after_identity": 16}
    x = {name: torch.randn(1, ch, 8, 12).contiguous(memory_format=CL) for name, ch in inputs.items()}
    expected = {name: model[name](x[name]) for name in inputs}
    fast = _gemm_blocks(copy.deepcopy(model))
    assert mark_input_overwrites(fast) == 6
    marked = {name for name, m in fast.named_modules() if isinstance(m, GemmFasterNetBlock) and m.overwrite_input}
    expected_marks = {"chain.1", "chain.2", "projected.block", "stage.blocks.0", "stage.blocks.1"}
    assert marked == expected_marks | {"first_stage.blocks.1"}
    with torch.inference_mode():
        for name in inputs:
            kept = x[name].clone()
            torch.testing.assert_close(fast[name](x[name]), expected[name], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(x[name], kept)  # the caller's tensor is never written
