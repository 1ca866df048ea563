"""LAS2-S/M/L: key manifests, parameter counts and bit-level parity with the authors' outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import las2
from las2.models.cost_volume import correlation_volume
from las2.models.upsampling import context_upsample

PARAMS = {"las2-s": 6_040_420, "las2-m": 10_385_044, "las2-l": 27_099_988}
ENTRIES = {"las2-s": 336, "las2-m": 504, "las2-l": 728}
CL = torch.channels_last


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_parameter_counts(name: str) -> None:
    model = las2.create_model(name)
    assert sum(p.numel() for p in model.parameters()) == PARAMS[name]
    assert len(model.state_dict()) == ENTRIES[name]


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_state_dict_matches_official_manifest(name: str, shared_dir: Path, read_key_manifest) -> None:
    manifest = read_key_manifest(shared_dir / "reference" / "las2" / f"keys_{name[-1]}.tsv")
    state = las2.create_model(name).state_dict()
    assert set(state) == set(manifest)
    for key, tensor in state.items():
        shape, dtype = manifest[key]
        assert tuple(tensor.shape) == shape, key
        assert str(tensor.dtype).removeprefix("torch.") == dtype, key
    assert not any(k in state for k in ("image_mean", "image_std", "normalize.image_mean"))


@pytest.fixture(scope="module")
def reference_s(shared_dir: Path):
    from safetensors.torch import load_file

    ref = shared_dir / "reference" / "las2"
    model = las2.create_model("las2-s", weights=ref / "las2_s_random.safetensors")
    vectors = load_file(str(ref / "vectors_s.safetensors"))
    return model, vectors


def _assert_close(actual: torch.Tensor, expected: torch.Tensor, atol: float) -> None:
    assert actual.shape == expected.shape
    diff = (actual - expected).abs().max().item()
    scale = expected.abs().mean().item()
    assert diff <= atol and diff <= 1e-4 * max(scale, 1.0), f"max abs diff {diff} (mean magnitude {scale})"


def test_s_inference_parity(reference_s) -> None:
    model, v = reference_s
    with torch.no_grad():
        disp = model(v["left"].float(), v["right"].float(), test_mode=True)
    _assert_close(disp, v["test_disp"], 1e-3)


def test_s_training_and_feature_parity(reference_s) -> None:
    model, v = reference_s
    with torch.no_grad():
        preds, feats_l, feats_r = model(v["left"].float(), v["right"].float(), kd_mode=True)
    _assert_close(preds[0], v["train_disp_up"], 1e-3)
    _assert_close(preds[1], v["train_disp_linear"], 1e-3)
    for i in range(4):
        _assert_close(feats_l[i], v[f"features_left_{i}"], 1e-4)
        _assert_close(feats_r[i], v[f"features_right_{i}"], 1e-4)
    plain = model(v["left"].float(), v["right"].float())
    assert isinstance(plain, list) and len(plain) == 2


def test_uint8_input_equals_float(reference_s) -> None:
    model, v = reference_s
    left, right = v["left"][..., :64, :128], v["right"][..., :64, :128]
    with torch.no_grad():
        a = model(left, right, test_mode=True)
        b = model(left.float(), right.float(), test_mode=True)
    assert torch.equal(a, b)


def test_infer_matches_test_mode_and_confidence_range(reference_s) -> None:
    model, v = reference_s
    left, right = v["left"].float()[..., :128, :256], v["right"].float()[..., :128, :256]
    disp, conf = model.infer(left, right)
    with torch.no_grad():
        assert torch.equal(disp, model(left, right, test_mode=True))
    assert conf.shape == disp.shape
    assert conf.min() >= 0 and conf.max() <= 1


def _reference_correlation(left: torch.Tensor, right: torch.Tensor, num_disp: int) -> torch.Tensor:
    b, c, h, w = left.shape
    volume = torch.zeros(b, num_disp, h, w)
    for d in range(num_disp):
        if d == 0:
            volume[:, 0] = (left * right).mean(1)
        elif d < w:
            volume[:, d, :, d:] = (left[..., d:] * right[..., :-d]).mean(1)
    return volume


def test_correlation_volume_definition() -> None:
    torch.manual_seed(0)
    left, right = torch.randn(2, 40, 5, 30), torch.randn(2, 40, 5, 30)
    ours = correlation_volume(left, right, 48)  # D > w: shifts beyond the image are zero
    assert ours.shape == (2, 48, 5, 30)
    torch.testing.assert_close(ours, _reference_correlation(left, right, 48), rtol=0, atol=1e-6)
    assert ours[:, 30:].abs().max() == 0


def test_context_upsample_definition() -> None:
    """Row-major 3×3 neighbourhood, zero padding, nearest ×4, weighted sum (checked against F.unfold)."""
    torch.manual_seed(0)
    disp = torch.rand(2, 1, 6, 7) * 10
    weights = torch.softmax(torch.randn(2, 9, 24, 28), dim=1)
    neighbours = torch.nn.functional.unfold(disp, 3, padding=1).view(2, 9, 6, 7)
    neighbours = torch.nn.functional.interpolate(neighbours, scale_factor=4, mode="nearest")
    expected = (neighbours * weights).sum(1, keepdim=True)
    torch.testing.assert_close(context_upsample(disp, weights), expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("size", [(32, 32), (64, 96)])
def test_small_sizes_run(size: tuple[int, int]) -> None:
    model = las2.create_model("las2-s")
    x = torch.rand(1, 3, *size) * 255
    with torch.no_grad():
        out = model(x, x, test_mode=True)
    assert out.shape == (1, 1, *size) and torch.isfinite(out).all()


@pytest.mark.parametrize("size", [(33, 64), (64, 65), (250, 500)])
def test_sizes_not_multiple_of_32_are_rejected(size: tuple[int, int]) -> None:
    model = las2.create_model("las2-s")
    x = torch.zeros(1, 3, *size)
    with pytest.raises(ValueError, match="multiples of 32"):
        model(x, x, test_mode=True)


def test_output_range_and_max_disp_check() -> None:
    model = las2.create_model("las2-s")
    x = torch.rand(1, 3, 64, 64) * 255
    with torch.no_grad():
        out = model(x, x, test_mode=True)
    assert out.min() >= 0 and out.max() <= 4 * 47 + 1e-4
    with pytest.raises(ValueError, match="max_disp"):
        model(x, x, max_disp=256, test_mode=True)


def test_components_default_to_reference_and_hold_no_state() -> None:
    from las2.deploy.inference import InferenceOptions

    model = las2.create_model("las2-s")
    assert model.correlation.method == "reference" and model.correlation_backward == "fused"
    assert model.parts == {"correlation": "reference", "regression": "reference", "upsample": "reference"}
    assert not model.normalize.fused and not model.batch_views and model.renormalize_left
    keys = list(model.state_dict())
    model.use_inference_components(InferenceOptions(batch_views=True))
    assert model.parts["correlation"] == "band" and model.parts["upsample"] == "banded" and model.batch_views
    assert model.renormalize_left
    model.use_inference_components(InferenceOptions(precision="bf16"))
    assert not model.renormalize_left  # bf16 keeps its (half-size) normalised left image
    assert list(model.state_dict()) == keys  # swapping components never changes the checkpoint format
    model.load_state_dict(las2.create_model("las2-s").state_dict(), strict=True)


@pytest.mark.parametrize("uint8", [False, True], ids=["float", "uint8"])
def test_normalising_the_left_view_again_is_the_same_function(uint8: bool) -> None:
    """``renormalize_left`` (the context head normalises the left view again instead of keeping it) changes
    memory, not values."""
    torch.manual_seed(0)
    model = las2.create_model("las2-s").eval()
    left, right = (torch.randint(0, 256, (1, 3, 64, 96)) for _ in range(2))
    if not uint8:
        left, right = left.float(), right.float()
    outputs = []
    for renormalize in (True, False):
        model.renormalize_left = renormalize
        with torch.no_grad():
            outputs.append(model.infer(left, right))
    assert torch.equal(outputs[0][0], outputs[1][0]) and torch.equal(outputs[0][1], outputs[1][1])


def test_correlation_backward_reaches_the_component() -> None:
    """``correlation_backward`` (set by benchmarks/train_step.py) selects the component's backward."""
    torch.manual_seed(0)
    model = las2.create_model("las2-s").train()
    left = torch.rand(1, 3, 64, 256) * 255
    right = torch.roll(left, -4, dims=-1)
    weight = next(iter(model.fnet.parameters()))
    grads = {}
    for backward in ("fused", "autograd"):
        model.zero_grad()
        model.correlation_backward = backward
        assert model.correlation.backward == backward
        preds = model(left, right)
        (preds[0].mean() + preds[1].mean()).backward()
        grads[backward] = weight.grad.clone()
    assert grads["fused"].abs().max() > 0
    torch.testing.assert_close(grads["fused"], grads["autograd"], rtol=1e-3, atol=1e-6)


def test_training_components_switch_the_strips_and_keep_the_keys() -> None:
    """On the CPU the trainer's components turn on the transposed horizontal strips of every attention block;
    on CUDA the strips stay direct; the state-dict keys never change."""
    model = las2.create_model("las2-s")
    keys = list(model.state_dict())
    blocks = (model.cost_agg.att0, model.cost_agg.att2, model.cost_agg.att4)
    model.use_training_components("cuda")
    assert {block.strip_mode for block in blocks} == {"direct"}
    model.use_training_components("cpu")
    assert {block.strip_mode for block in blocks} == {"transposed"}
    assert list(model.state_dict()) == keys


@pytest.mark.parametrize("channels_last", [False, True])
def test_transposed_strips_are_the_same_function(channels_last: bool) -> None:
    """Strip attention with transposed 1×k convolutions: the outputs and every gradient of the direct form
    (float64, so that only the summation order could differ)."""
    from las2.models.aggregation import StripAttention

    torch.manual_seed(0)
    direct = StripAttention(16, 8).double()
    transposed = StripAttention(16, 8).double()
    transposed.load_state_dict(direct.state_dict())
    transposed.strip_mode = "transposed"
    cost, guide = torch.randn(2, 16, 12, 40, dtype=torch.float64), torch.randn(2, 8, 12, 40, dtype=torch.float64)
    if channels_last:
        cost, guide = cost.contiguous(memory_format=CL), guide.contiguous(memory_format=CL)
    results = []
    for block in (direct, transposed):
        c, g = cost.clone().requires_grad_(True), guide.clone().requires_grad_(True)
        out = block(c, g)
        out.square().mean().backward()
        results.append([out.detach(), c.grad, g.grad] + [p.grad for p in block.parameters()])
    assert results[0][-1].abs().max() > 0
    for got, want in zip(results[1], results[0], strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def _written_out_strip_attention(att, cost: torch.Tensor, guide: torch.Tensor) -> torch.Tensor:
    a = att.conv0(guide)
    b7, b11, b21 = (getattr(att, f"conv{i}_2")(getattr(att, f"conv{i}_1")(a)) for i in range(3))
    return att.conv3(a + b7 + b11 + b21) * cost


def _written_out_aggregation(agg, cost: torch.Tensor, feats: list[torch.Tensor]) -> torch.Tensor:
    x = _written_out_strip_attention(agg.att0, agg.conv0(cost), feats[0])
    t2 = _written_out_strip_attention(agg.att2, agg.conv2(agg.conv1(x)), feats[1])
    t4 = _written_out_strip_attention(agg.att4, agg.conv4(agg.conv3(t2)), feats[2])
    t5 = torch.relu(agg.conv5(t4) + agg.redir2(t2))
    return torch.relu(agg.conv6(t5) + agg.redir1(x))


def test_in_place_aggregation_sums_keep_autocast_promotion() -> None:
    """Under bf16 autocast some sums mix a bfloat16 convolution output with a float32 residual: the in-place
    forms then give what ``+`` and ``*`` give (a float32 result), so the values match the written-out formula."""
    from las2.models.aggregation import CostAggregation, add_into

    target, other = torch.ones(2, dtype=torch.bfloat16), torch.full((2,), 1.0 + 2**-10)
    assert add_into(target, other).dtype == torch.float32 and target[0] == 1  # promoted: a new tensor
    torch.manual_seed(0)
    agg = CostAggregation((1, 2, 2), 2.0, 16, (8, 12, 20)).eval()
    cost = torch.randn(1, 16, 16, 24)
    feats = [torch.randn(1, c, h, w) for c, h, w in ((8, 16, 24), (12, 8, 12), (20, 4, 6))]
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        expected = _written_out_aggregation(agg, cost, feats)
        got = agg(cost, feats)
    assert got.dtype == expected.dtype and torch.equal(got, expected)


@pytest.mark.parametrize("grad", [True, False], ids=["training", "inference"])
def test_in_place_aggregation_sums_are_the_written_out_function(grad: bool) -> None:
    """The aggregation sums its strip branches, skips and ReLUs in place: the same values, bit for bit, as the
    written-out formula, and (in training mode, float64) the same gradients up to the order in which autograd
    accumulates them; without gradients the gate map becomes the output."""
    from las2.models.aggregation import CostAggregation

    torch.manual_seed(0)
    agg = CostAggregation((1, 2, 2), 2.0, 16, (8, 12, 20)).double()
    agg.train(grad)
    for p in agg.parameters():
        torch.nn.init.normal_(p, std=0.2)
    cost = torch.randn(2, 16, 16, 24, dtype=torch.float64)
    feats = [torch.randn(2, c, h, w, dtype=torch.float64) for c, h, w in ((8, 16, 24), (12, 8, 12), (20, 4, 6))]
    results = []
    for forward in (_written_out_aggregation, lambda m, c, f: m(c, f)):
        inputs = [t.clone().requires_grad_(grad) for t in (cost, *feats)]
        with torch.set_grad_enabled(grad):
            out = forward(agg, inputs[0], inputs[1:])
        got = [out.detach()]
        if grad:
            agg.zero_grad()
            out.square().mean().backward()
            got += [t.grad for t in inputs] + [p.grad.clone() for p in agg.parameters()]
        results.append(got)
    assert results[0][0].abs().max() > 0 and torch.equal(results[1][0], results[0][0])
    assert len(results[1]) == (len(list(agg.parameters())) + 5 if grad else 1)
    for got, want in zip(results[1][1:], results[0][1:], strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"batch_views": True}, {"graph_ops": True, "fast_correlation": "gather"}, {"channels_last": False}],
    ids=["fast", "batch-views", "graph", "nchw"],
)
def test_inference_components_on_the_plain_model_match_reference(reference_s, overrides) -> None:
    """The components alone (no module transforms): the same forward gives the reference outputs."""
    import copy

    from las2.deploy.inference import InferenceOptions

    model, v = reference_s
    left, right = v["left"].float()[..., :128, :320], v["right"].float()[..., :128, :320]
    with torch.no_grad():
        ref_d, ref_c = model.infer(left, right)
        swapped = copy.deepcopy(model)
        swapped.use_inference_components(InferenceOptions(**overrides))
        d, c = swapped.infer(left, right)
        assert torch.equal(d, swapped(left, right, test_mode=True))
    assert (d - ref_d).abs().max().item() <= 1e-3
    assert (c - ref_c).abs().max().item() <= 1e-4


def test_training_updates_batchnorm_statistics_left_view_first() -> None:
    """The training pass keeps the official order (left, then right) of BatchNorm running-statistic updates."""
    import copy

    torch.manual_seed(0)
    model = las2.create_model("las2-s").train()
    manual = copy.deepcopy(model)
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    with torch.no_grad():
        model(left, right, kd_mode=True)
        manual.fnet(manual.normalize(left))
        manual.fnet(manual.normalize(right))
    stats = [(k, v) for k, v in model.fnet.state_dict().items() if "running" in k]
    assert stats
    for key, value in stats:
        assert torch.equal(value, manual.fnet.state_dict()[key]), key


@pytest.mark.parametrize(
    "dtype, channels_last", [(torch.float32, False), (torch.float32, True), (torch.bfloat16, True)]
)
def test_normalizer_takes_uint8_images(dtype, channels_last):
    """uint8 and float32 images of the same pixels normalise to the same tensor, in the reference and in the
    fused component (which normalises the uint8 image's float32 copy in place)."""
    from las2.models.las2 import ImageNormalizer

    image = torch.randint(0, 256, (2, 3, 8, 12), dtype=torch.uint8)
    reference = ImageNormalizer()
    expected = reference(image.float())
    torch.testing.assert_close(reference(image), expected, rtol=0, atol=0)
    fused = ImageNormalizer()
    fused.fused, fused.output_dtype, fused.channels_last = True, dtype, channels_last
    out = fused(image)
    assert out.dtype == dtype and out.is_contiguous(memory_format=CL if channels_last else torch.contiguous_format)
    assert torch.equal(out, fused(image.float()))
    torch.testing.assert_close(out.float(), expected, rtol=1e-2 if dtype == torch.bfloat16 else 1e-6, atol=1e-2)
