"""LAS2-H: key manifest, parity with the authors' outputs, output order, iterations, lookup and input sizes."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import torch
from torch import nn

import las2
from las2.errors import InputError
from las2.models.cost_volume import correlation_volume, groupwise_correlation
from las2.models.las2_h import LAS2H
from las2.models.lookup import GeometryEncodingVolume, all_pairs_correlation, column_index

H_PARAMS = 11_573_487
H_ENTRIES = 540


def _images(h: int, w: int, seed: int = 0, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(batch, 3, h, w, generator=g) * 255
    right = torch.roll(left, shifts=-3, dims=-1)  # a constant 3 px disparity, plus noise
    right = (right + torch.rand(batch, 3, h, w, generator=g) * 10).clamp(0, 255)
    return left, right


@pytest.fixture(scope="module")
def tiny_h() -> LAS2H:
    """Random-weight LAS2-H (eval mode) for shape and behaviour tests on small images."""
    torch.manual_seed(0)
    return las2.create_model("las2-h")


# --- keys ------------------------------------------------------------------------------------------------------


def test_h_state_dict_matches_official_manifest(shared_dir: Path, read_key_manifest) -> None:
    manifest = read_key_manifest(shared_dir / "reference" / "las2" / "keys_h.tsv")
    model = las2.create_model("las2-h")
    state = model.state_dict()
    assert len(state) == len(manifest) == H_ENTRIES
    assert set(state) == set(manifest)
    for key, tensor in state.items():
        shape, dtype = manifest[key]
        assert tuple(tensor.shape) == shape, key
        assert str(tensor.dtype).removeprefix("torch.") == dtype, key
    assert sum(p.numel() for p in model.parameters()) == H_PARAMS
    assert not any(k.endswith(("image_mean", "image_std", "dx")) for k in state)
    assert torch.equal(model.dx.flatten(), torch.arange(-4, 5, dtype=torch.float32))
    assert model.dx.shape == (1, 1, 9, 1)


def test_h_has_no_adaptive_pooling(tiny_h: LAS2H) -> None:
    adaptive = (nn.AdaptiveMaxPool2d, nn.AdaptiveAvgPool2d)
    assert not [name for name, m in tiny_h.named_modules() if isinstance(m, adaptive)]


# --- parity with the reference vectors ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference_h(shared_dir: Path):
    """Reference model, vectors and its two outputs (test mode, kd/training mode), computed once."""
    from safetensors.torch import load_file

    ref = shared_dir / "reference" / "las2"
    model = las2.create_model("las2-h", weights=ref / "las2_h_random.safetensors")
    v = load_file(str(ref / "vectors_h.safetensors"))
    left, right = v["left"].float(), v["right"].float()
    with torch.no_grad():
        test = model(left, right, test_mode=True)
        train = model(left, right, kd_mode=True)
    return v, test, train


def _assert_close(actual: torch.Tensor, expected: torch.Tensor, atol: float = 1e-3) -> None:
    assert actual.shape == expected.shape
    diff = (actual - expected).abs().max().item()
    scale = expected.abs().mean().item()
    assert diff <= atol and diff <= 1e-4 * max(scale, 1.0), f"max abs diff {diff} (mean magnitude {scale})"


def test_h_inference_parity(reference_h) -> None:
    v, test, _ = reference_h
    _assert_close(test, v["test_disp"])


def test_h_training_outputs_parity_and_order(reference_h) -> None:
    v, test, (preds, feats_l, feats_r) = reference_h
    assert isinstance(preds, list) and len(preds) == 5  # 4 iterations + the bilinear initial disparity
    for i, pred in enumerate(preds):
        _assert_close(pred, v[f"train_pred_{i}"])
    # index 0 is the last iteration: what test mode returns (CPU kernels are not always bit-reproducible between
    # calls, hence a tolerance), and the iterations moved the estimate, so the order is observable
    torch.testing.assert_close(preds[0], test, atol=1e-3, rtol=0)
    assert (preds[0] - preds[1]).abs().max() > 1e-2
    shapes = [(40, 64, 128), (80, 32, 64), (160, 16, 32), (320, 8, 16)]
    assert [tuple(f.shape[1:]) for f in feats_l] == shapes
    assert [tuple(f.shape[1:]) for f in feats_r] == shapes


# --- iterations -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "4"])
def test_iters_below_one_is_a_clear_error(tiny_h: LAS2H, bad) -> None:
    left, right = _images(32, 32)
    with pytest.raises(ValueError, match="iters must be an integer >= 1") as info:
        tiny_h(left, right, iters=bad, test_mode=True)
    assert isinstance(info.value, InputError)  # the CLI prints it as one line
    with pytest.raises(ValueError, match="iters"):
        las2.create_model("las2-h", iters=bad)


def test_iters_sets_output_count_and_only_last_is_upsampled_in_test_mode(tiny_h: LAS2H) -> None:
    left, right = _images(32, 64)
    calls = []
    handle = tiny_h.spx_gru.register_forward_hook(lambda *args: calls.append(1))
    try:
        with torch.no_grad():
            preds = tiny_h(left, right, iters=3)
            assert len(preds) == 4 and len(calls) == 3
            calls.clear()
            test = tiny_h(left, right, iters=3, test_mode=True)
            assert len(calls) == 1
            one = tiny_h(left, right, iters=1)
    finally:
        handle.remove()
    torch.testing.assert_close(test, preds[0], atol=1e-3, rtol=0)
    assert len(one) == 2
    torch.testing.assert_close(one[0], preds[-2], atol=1e-3, rtol=0)  # iteration 1 ignores how many follow
    torch.testing.assert_close(one[1], preds[-1], atol=1e-3, rtol=0)


def test_default_iters_come_from_the_builder() -> None:
    model = las2.create_model("las2-h", iters=2)
    left, right = _images(32, 32)
    with torch.no_grad():
        assert len(model(left, right)) == 3
        assert len(model(left, right, iters=5)) == 6


def test_max_disp(tiny_h: LAS2H) -> None:
    left, right = _images(32, 32)
    with torch.no_grad():
        tiny_h(left, right, max_disp=192, iters=1, test_mode=True)
        with pytest.raises(ValueError, match="max_disp"):
            tiny_h(left, right, max_disp=256, iters=1, test_mode=True)


# --- input sizes ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(64, 96), (96, 160)])
def test_sizes_that_are_multiples_of_32_work(tiny_h: LAS2H, size: tuple[int, int]) -> None:
    left, right = _images(*size)
    with torch.no_grad():
        preds = tiny_h(left, right, iters=1)
    assert len(preds) == 2
    assert all(p.shape == (1, 1, *size) and torch.isfinite(p).all() for p in preds)


def test_batches_are_independent(tiny_h: LAS2H) -> None:
    left, right = _images(32, 64, batch=2)
    with torch.no_grad():
        both = tiny_h(left, right, iters=2, test_mode=True)
        second = tiny_h(left[1:], right[1:], iters=2, test_mode=True)
    assert both.shape == (2, 1, 32, 64)
    torch.testing.assert_close(both[1:], second, atol=1e-4, rtol=0)


@pytest.mark.parametrize("size", [(70, 96), (64, 100), (63, 95)])
def test_other_sizes_raise_a_clear_error(tiny_h: LAS2H, size: tuple[int, int]) -> None:
    left, right = _images(*size)
    with pytest.raises(ValueError, match="multiples of 32"):
        tiny_h(left, right, test_mode=True)


def test_mismatched_views_raise(tiny_h: LAS2H) -> None:
    left, _ = _images(64, 64)
    _, right = _images(64, 96)
    with pytest.raises(ValueError, match="same shape"):
        tiny_h(left, right, test_mode=True)


def test_infer_returns_disparity_and_confidence(tiny_h: LAS2H) -> None:
    left, right = _images(64, 96)
    disp, conf = tiny_h.infer(left, right, iters=2)
    with torch.no_grad():
        expected = tiny_h(left, right, iters=2, test_mode=True)
    torch.testing.assert_close(disp, expected, atol=1e-3, rtol=0)
    assert conf.shape == disp.shape
    assert conf.min() >= 0 and conf.max() <= 1


def test_training_backward_and_detached_iterations() -> None:
    torch.manual_seed(1)
    model = las2.create_model("las2-h").train()
    left, right = _images(32, 64)
    preds = model(left, right, iters=2)
    preds[0].mean().backward(retain_graph=True)
    # the last prediction reaches the encoder through the lookup volumes ...
    assert model.fnet.backbone.patch_embed.proj.weight.grad is not None
    assert model.update_block.gru04.conv1[0].weight.grad is not None
    # ... but the disparity is detached at each iteration, so the aggregation only learns from init_bilinear
    assert model.cost_agg.conv0[0].block.mlp[0].weight.grad is None
    preds[-1].mean().backward()
    assert model.cost_agg.conv0[0].block.mlp[0].weight.grad is not None


# --- correlation and lookup -----------------------------------------------------------------------------------


def test_group_mean_equals_plain_correlation() -> None:
    g = torch.Generator().manual_seed(0)
    left, right = torch.randn(2, 40, 5, 30, generator=g), torch.randn(2, 40, 5, 30, generator=g)
    groups = groupwise_correlation(left, right, num_disp=48, num_groups=8)  # 48 > w: zero columns too
    assert groups.shape == (2, 8, 48, 5, 30)
    plain = correlation_volume(left, right, num_disp=48)
    torch.testing.assert_close(groups.mean(dim=1), plain, atol=1e-6, rtol=0)
    # each group is the plain correlation of its 5 contiguous channels
    for group in (0, 3, 7):
        channels = slice(5 * group, 5 * group + 5)
        expected = correlation_volume(left[:, channels], right[:, channels], num_disp=48)
        torch.testing.assert_close(groups[:, group], expected, atol=1e-6, rtol=0)
    assert torch.all(groups[..., 47, :, :40] == 0)  # x < d has no match


def test_all_pairs_correlation_includes_every_column() -> None:
    g = torch.Generator().manual_seed(1)
    left, right = torch.randn(1, 40, 3, 8, generator=g), torch.randn(1, 40, 3, 8, generator=g)
    pairs = all_pairs_correlation(left, right)
    assert pairs.shape == (1, 3, 8, 8)
    y, x, v = 2, 1, 6  # v > x
    torch.testing.assert_close(pairs[0, y, x, v], (left[0, :, y, x] * right[0, :, y, v]).mean())


def _interp(values: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
    """Direct 1-D linear interpolation: values (..., n) at positions (..., T), zero outside [0, n − 1]."""
    n = values.shape[-1]
    i0 = torch.floor(positions)
    alpha = positions - i0

    def at(index: torch.Tensor) -> torch.Tensor:
        inside = (index >= 0) & (index <= n - 1)
        picked = torch.gather(values, -1, index.clamp(0, n - 1).long())
        return torch.where(inside, picked, torch.zeros_like(picked))

    return (1 - alpha) * at(i0) + alpha * at(i0 + 1)


def _reference_lookup(group_volume, left, right, disp):
    """The spec's lookup written with gathers: B×162×h×w, channels [geo0 (g·9+t), corr0, geo1, corr1]."""
    b, g, d, h, w = group_volume.shape
    taps = torch.arange(-4, 5, dtype=torch.float32)
    geo = group_volume.permute(0, 3, 4, 1, 2)  # B×h×w×G×D
    pairs = all_pairs_correlation(left, right)  # B×h×w×w
    x = torch.arange(w, dtype=torch.float32).view(1, 1, w, 1)
    delta = disp[:, 0].unsqueeze(-1)  # B×h×w×1
    blocks = []
    for level in range(2):
        s = 2**level
        if level:
            geo = (geo[..., 0::2] + geo[..., 1::2]) / 2
            pairs = (pairs[..., 0::2] + pairs[..., 1::2]) / 2
        u = (delta / s + taps).unsqueeze(-2).expand(b, h, w, g, 9)
        blocks.append(_interp(geo, u).reshape(b, h, w, g * 9))
        blocks.append(_interp(pairs, x / s - delta / s + taps))
    return torch.cat(blocks, dim=-1).permute(0, 3, 1, 2)


def test_lookup_matches_direct_interpolation() -> None:
    g = torch.Generator().manual_seed(2)
    b, h, w = 2, 3, 16
    left, right = torch.randn(b, 40, h, w, generator=g), torch.randn(b, 40, h, w, generator=g)
    group_volume = groupwise_correlation(left, right, 48, 8)
    # disparities from below 0 to beyond 47 exercise the zero padding at both ends of both pyramids
    disp = torch.rand(b, 1, h, w, generator=g) * 60 - 6
    volume = GeometryEncodingVolume(group_volume, left, right, num_levels=2, radius=4)
    taps = torch.linspace(-4, 4, 9).view(1, 1, 9, 1)
    out = volume.lookup(disp, column_index(disp), taps)
    assert out.shape == (b, 162, h, w) and out.is_contiguous()
    assert volume.channels == 162
    torch.testing.assert_close(out, _reference_lookup(group_volume, left, right, disp), atol=1e-5, rtol=0)


def test_lookup_at_integer_disparity_reads_the_volume() -> None:
    g = torch.Generator().manual_seed(3)
    left, right = torch.randn(1, 40, 2, 8, generator=g), torch.randn(1, 40, 2, 8, generator=g)
    group_volume = groupwise_correlation(left, right, 48, 8)
    disp = torch.full((1, 1, 2, 8), 2.0)
    out = GeometryEncodingVolume(group_volume, left, right).lookup(
        disp, column_index(disp), torch.linspace(-4, 4, 9).view(1, 1, 9, 1)
    )
    # channel g·9 + (t + 4) of level 0 holds Gv[g, δ + t]; tap 0 of group 5 is Gv[5, 2]
    torch.testing.assert_close(out[0, 5 * 9 + 4], group_volume[0, 5, 2], atol=1e-6, rtol=0)
    # corr_0 tap +1 at column x is A0[x, x − δ + 1]
    pairs = all_pairs_correlation(left, right)
    torch.testing.assert_close(out[0, 72 + 5, 1, 6], pairs[0, 1, 6, 5], atol=1e-6, rtol=0)


class _Lookup(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("dx", torch.linspace(-4, 4, 9).view(1, 1, 9, 1), persistent=False)

    def forward(self, group_volume, left, right, disp):
        volume = GeometryEncodingVolume(group_volume, left, right)
        return volume.lookup(disp, column_index(disp), self.dx)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_lookup_exports_to_onnx_and_matches_onnxruntime() -> None:
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    g = torch.Generator().manual_seed(4)
    left, right = torch.randn(1, 40, 4, 16, generator=g), torch.randn(1, 40, 4, 16, generator=g)
    group_volume = groupwise_correlation(left, right, 48, 8)
    disp = torch.rand(1, 1, 4, 16, generator=g) * 50 - 2
    module = _Lookup().eval()
    buffer = io.BytesIO()
    torch.onnx.export(module, (group_volume, left, right, disp), buffer, opset_version=17, dynamo=False)
    graph = onnx.load_from_string(buffer.getvalue()).graph
    assert "GridSample" in {node.op_type for node in graph.node}
    session = ort.InferenceSession(buffer.getvalue(), providers=["CPUExecutionProvider"])
    inputs = [group_volume, left, right, disp]
    feed = {spec.name: t.numpy() for spec, t in zip(session.get_inputs(), inputs, strict=True)}
    (result,) = session.run(None, feed)
    expected = module(*inputs)
    torch.testing.assert_close(torch.from_numpy(result), expected, atol=1e-5, rtol=0)


# --- components ------------------------------------------------------------------------------------------------


def test_a_built_model_runs_the_reference_components(tiny_h: LAS2H) -> None:
    from las2.models.lookup import GridSampleEncoding
    from las2.models.update import UpdateBlock
    from las2.models.upsampling import disparity_regression, softmax_upsample

    assert type(tiny_h.encoding) is GridSampleEncoding and type(tiny_h.update_block) is UpdateBlock
    assert tiny_h.regression is disparity_regression and tiny_h.upsample is softmax_upsample
    assert tiny_h.compute_format == (None, None)
    assert not any(k.startswith(("encoding", "regression", "upsample")) for k in tiny_h.state_dict())


def test_update_block_without_mask_gives_the_same_step(tiny_h: LAS2H) -> None:
    g = torch.Generator().manual_seed(6)
    b, h, w = 1, 4, 6
    hidden, inp = torch.randn(b, 64, h, w, generator=g), torch.randn(b, 64, h, w, generator=g)
    lookup, disp = torch.randn(b, 162, h, w, generator=g), torch.rand(b, 1, h, w, generator=g) * 10
    att = torch.rand(b, 1, h, w, generator=g)
    block = tiny_h.update_block
    with torch.no_grad():
        assert block.context(inp) is inp
        h1, mask, d1 = block(hidden, inp, lookup, disp, att)
        h2, no_mask, d2 = block(hidden, inp, lookup, disp, att, need_mask=False)
    assert mask.shape == (b, 16, h, w) and no_mask is None
    assert torch.equal(h1, h2) and torch.equal(d1, d2)


def test_h_pass_keeps_features_and_softmax_only_when_asked() -> None:
    """Test-mode passes drop the feature lists and the initial softmax (less memory through the iterations);
    kd_mode keeps the features and infer the softmax for its confidence."""
    torch.manual_seed(0)
    model = las2.create_model("las2-h").eval()
    left, right = (torch.rand(1, 3, 64, 96) * 255 for _ in range(2))
    with torch.no_grad():
        bare = model._run(left, right, None, 1, every=False)
        kept = model._run(left, right, None, 1, every=False, keep_features=True, keep_prob=True)
        disparity, confidence = model.infer(left, right, iters=1)
    assert bare.feats_l is None and bare.feats_r is None and bare.prob is None
    assert len(kept.feats_l) == len(kept.feats_r) == 4 and kept.prob.shape == (1, 48, 16, 24)
    assert torch.equal(bare.predictions[-1], kept.predictions[-1]) and torch.equal(disparity, bare.predictions[-1])
    assert confidence.shape == (1, 1, 64, 96) and 0 <= confidence.min() and confidence.max() <= 1
