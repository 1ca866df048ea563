"""The optimised inference copy reproduces the models (reference vectors) and leaves the original intact."""

from __future__ import annotations

import pytest
import torch

from las2.deploy.blocks import GemmFasterNetBlock
from las2.deploy.inference import InferenceOptions, block_parts, optimize_for_inference
from las2.models.aggregation import StripAttention
from las2.models.layers import FasterNetBlock
from las2.models.parts import part_names


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"channels_last": False},
        {"fast_correlation": "inplace"},
        {"gemm_blocks": False, "fast_norm": False},
        {"fast_correlation": None, "fast_upsample": False},
        {"batch_views": True},
    ],
    ids=["all", "nchw", "corr-inplace", "no-gemm", "model-ops", "batch-views"],
)
def test_optimized_s_reproduces_reference(reference_s, overrides):
    model, vectors = reference_s
    fast = optimize_for_inference(model, **overrides)
    left, right = vectors["left"].float(), vectors["right"].float()
    with torch.inference_mode():
        disp = fast(left, right)
    assert disp.shape == vectors["test_disp"].shape
    assert disp.dtype == torch.float32
    assert (disp - vectors["test_disp"]).abs().max().item() <= 1e-3


def test_optimized_infer_matches_model_infer(model_s):
    fast = optimize_for_inference(model_s)
    assert fast.counts["batchnorms_left"] == 0
    assert fast.counts["gemm_blocks"] == 22
    torch.manual_seed(1)
    left, right = torch.rand(2, 3, 64, 256) * 255, torch.rand(2, 3, 64, 256) * 255
    with torch.inference_mode():
        ref_d, ref_c = model_s.infer(left, right)
        disp, conf = fast.infer(left, right)
        disp_fwd = fast(left, right)
    assert (disp - ref_d).abs().max().item() <= 1e-3
    assert (conf - ref_c).abs().max().item() <= 1e-4
    assert torch.equal(disp, disp_fwd)


def test_original_model_is_untouched(model_s):
    before = {k: v.clone() for k, v in model_s.state_dict().items()}
    optimize_for_inference(model_s)
    after = model_s.state_dict()
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_inplace_transforms_the_given_model(randomize_bn):
    import las2

    torch.manual_seed(0)
    model = randomize_bn(las2.create_model("las2-s"))
    fast = optimize_for_inference(model, inplace=True)
    assert fast.model is model
    assert fast.counts["batchnorms_left"] == 0


def test_inference_model_has_no_training_outputs(model_s):
    fast = optimize_for_inference(model_s, InferenceOptions(gemm_blocks=False))
    with pytest.raises(ValueError, match="test-mode"):
        fast(torch.zeros(1, 3, 64, 256), torch.zeros(1, 3, 64, 256), test_mode=False)


def test_bad_correlation_option(model_s):
    with pytest.raises(ValueError, match="fast_correlation"):
        optimize_for_inference(model_s, fast_correlation="unfold")


@pytest.mark.slow
def test_optimized_h_reproduces_reference(reference_h):
    model, vectors = reference_h
    fast = optimize_for_inference(model)
    left, right = vectors["left"].float(), vectors["right"].float()
    with torch.inference_mode():
        disp = fast(left, right)
        assert (disp - vectors["test_disp"]).abs().max().item() <= 1e-3
        # fewer iterations, through infer, on a crop
        crop_l, crop_r = left[..., :128, :256], right[..., :128, :256]
        ref_d, ref_c = model.infer(crop_l, crop_r, iters=2)
        d, c = fast.infer(crop_l, crop_r, iters=2)
    assert (d - ref_d).abs().max().item() <= 1e-3
    assert (c - ref_c).abs().max().item() <= 1e-4


@pytest.mark.parametrize("variant", ["s", "h"])
def test_numpy_inputs_are_a_clear_type_error(model_s, variant):
    """docs/deployment.md passed sample_pair's numpy arrays to the model: "'numpy.ndarray' has no attribute 'dim'"."""
    import las2
    from las2.inference.sample import sample_pair

    left, right = sample_pair(64, 128)
    model = model_s if variant == "s" else las2.create_model("las2-h", weights=None).eval()
    fast = optimize_for_inference(model)
    for module in (model, fast):
        with pytest.raises(TypeError, match=r"got numpy.ndarray: convert with torch.from_numpy"):
            module(left, right)
    with pytest.raises(TypeError, match="torch.from_numpy"):
        fast.infer(left, torch.from_numpy(right))
    disp, conf = fast.infer(torch.from_numpy(left), torch.from_numpy(right))  # the documented conversion
    assert disp.shape == conf.shape == (1, 1, 64, 128)


def test_optimized_model_runs_the_models_own_forward(model_s):
    """One forward: the inference copy calls the wrapped LAS2's forward, with the fast components swapped in."""
    fast = optimize_for_inference(model_s)
    net = fast.model
    assert net.parts == {"correlation": "band", "regression": "pixel_row", "upsample": "banded"}
    assert net.correlation.method == "band"
    assert net.normalize.fused and net.correlation.channels_last
    calls = []
    net.register_forward_hook(lambda module, args, output: calls.append(output.shape))
    left, right = torch.rand(1, 3, 64, 256) * 255, torch.rand(1, 3, 64, 256) * 255
    with torch.inference_mode():
        fast(left, right)
    assert calls == [(1, 1, 64, 256)]
    assert not hasattr(fast, "_feed_forward")
    with pytest.raises(ValueError, match="iters applies to iterative models only"):
        fast.infer(left, right, iters=2)


def test_block_slots_are_filled_by_name_from_the_options(model_s):
    """The FasterNet blocks and strip attentions are part slots: the options name the form, the copy holds it."""
    assert set(part_names("fasternet_block")) == {"reference", "gemm", "onednn"}
    assert set(part_names("strip_attention")) == {"reference", "onednn"}
    assert block_parts(InferenceOptions()) == {"fasternet_block": "gemm", "strip_attention": "reference"}
    assert block_parts(InferenceOptions(gemm_blocks=False))["fasternet_block"] == "reference"

    def blocks(model: torch.nn.Module) -> list[torch.nn.Module]:
        return [m for m in model.modules() if isinstance(m, FasterNetBlock | GemmFasterNetBlock)]

    fast = optimize_for_inference(model_s).model
    assert blocks(fast) and all(isinstance(m, GemmFasterNetBlock) for m in blocks(fast))
    assert len(blocks(fast)) == len(blocks(model_s))
    plain = optimize_for_inference(model_s, InferenceOptions(gemm_blocks=False)).model
    assert all(type(m) is FasterNetBlock for m in blocks(plain))
    assert sum(isinstance(m, StripAttention) for m in fast.modules()) == 3


def test_inplace_residual_changes_no_value(model_s):
    """Blocks that write into their temporary input give bit-identical outputs, also with the features kept."""
    torch.manual_seed(1)
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    fast = optimize_for_inference(model_s)
    copying = optimize_for_inference(model_s, inplace_residual=False)
    assert fast.counts["inplace_blocks"] == 16 and copying.counts["inplace_blocks"] == 0
    assert torch.equal(fast(left, right), copying(left, right))
    for a, b in zip(fast.infer(left, right), copying.infer(left, right), strict=True):
        assert torch.equal(a, b)


def test_architecture_without_components_gets_generic_transforms_and_one_warning():
    """A third architecture: --optimize gives the generic module transforms and one clear warning."""
    import warnings

    from las2.deploy.inference import GenericOptimizationWarning
    from las2.train.tiny_model import TinyStereoNet

    torch.manual_seed(0)
    model = TinyStereoNet().eval()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fast = optimize_for_inference(model)
    assert [type(w.message) for w in caught] == [GenericOptimizationWarning]
    assert "TinyStereoNet defines no use_inference_components" in str(caught[0].message)
    left = torch.rand(1, 3, 64, 128) * 255
    right = torch.roll(left, -3, dims=-1)
    with torch.inference_mode():
        ref = model(left, right, test_mode=True)
        disp = fast(left, right)
    assert disp.shape == ref.shape
    assert (disp - ref).abs().max().item() <= 1e-3
    with pytest.raises(TypeError, match="TinyStereoNet has no infer"):
        fast.infer(left, right)
