"""The LAS2-H inference pass of las2.deploy.h_fast against the model's own test-mode forward."""

from __future__ import annotations

import pytest
import torch
from torch import nn

import las2
from las2.deploy.h_fast import ConvAct, fused_conv_available, groupwise_volume_pixels
from las2.deploy.inference import optimize_for_inference
from las2.models.cost_volume import groupwise_correlation


@pytest.mark.parametrize("act", ["relu", "sigmoid", "tanh", "none"])
@pytest.mark.parametrize("fused", [True, False])
def test_conv_act_matches_conv_then_activation(act, fused):
    if fused and not fused_conv_available():
        pytest.skip("this torch build has no oneDNN fused convolution")
    torch.manual_seed(0)
    conv = nn.Conv2d(12, 8, 3, 1, 1)
    module = ConvAct(conv, act)
    module.fused = fused
    x = torch.randn(2, 12, 9, 14).contiguous(memory_format=torch.channels_last)
    add = torch.randn(2, 8, 9, 14)
    ref_fn = {"relu": torch.relu, "sigmoid": torch.sigmoid, "tanh": torch.tanh, "none": lambda t: t}[act]
    with torch.no_grad():
        torch.testing.assert_close(module(x), ref_fn(conv(x)), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(module(x, add=add), ref_fn(conv(x) + add), atol=1e-5, rtol=1e-5)
    no_bias = ConvAct(conv, act, use_bias=False)
    with torch.no_grad():
        torch.testing.assert_close(no_bias(x), ref_fn(conv(x) - conv.bias.view(1, -1, 1, 1)), atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError):
        ConvAct(conv, "gelu")


def test_groupwise_volume_pixels_is_the_permuted_volume():
    torch.manual_seed(1)
    left, right = torch.randn(2, 40, 6, 20), torch.randn(2, 40, 6, 20)
    ref = groupwise_correlation(left, right, 24, 8)  # B×G×D×h×w
    for layout in (torch.contiguous_format, torch.channels_last):
        vol = groupwise_volume_pixels(
            left.contiguous(memory_format=layout), right.contiguous(memory_format=layout), 24, 8
        )
        torch.testing.assert_close(vol, ref.permute(0, 3, 4, 1, 2), atol=1e-6, rtol=1e-5)
    # more hypotheses than columns: the extra ones are zero
    vol = groupwise_volume_pixels(left[..., :10], right[..., :10], 24, 8)
    assert vol.shape == (2, 6, 10, 8, 24) and vol[..., 10:].abs().max() == 0


@pytest.fixture(scope="module")
def model_h():
    torch.manual_seed(3)
    model = las2.create_model("las2-h").eval()
    with torch.no_grad():  # non-trivial BatchNorm statistics, so folding is exercised
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
    return model


@pytest.mark.parametrize("iters", [1, 3])
def test_fast_h_matches_model(model_h, iters):
    torch.manual_seed(iters)
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    fast = optimize_for_inference(model_h)
    slow = optimize_for_inference(model_h, fast_h=False)
    assert fast.fast_h is not None and slow.fast_h is None
    with torch.inference_mode():
        ref = model_h(left, right, iters=iters, test_mode=True)
        out = fast(left, right, iters=iters)
        d, c = fast.infer(left, right, iters=iters)
        ref_d, ref_c = model_h.infer(left, right, iters=iters)
        twice = fast(left, right, iters=iters)  # buffers are reused across calls
    assert (out - ref).abs().max().item() <= 1e-3
    assert (d - ref_d).abs().max().item() <= 1e-3 and (c - ref_c).abs().max().item() <= 1e-4
    assert torch.equal(out, twice)


def test_autocast_runs_the_models_own_forward(model_h):
    """Under bf16 autocast the fast pass is skipped (its GEMMs write into fp32 buffers); outputs stay close."""
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    fast = optimize_for_inference(model_h)
    with torch.inference_mode():
        ref = fast(left, right, iters=2)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = fast(left, right, iters=2)
            d, c = fast.infer(left, right, iters=2)
    assert torch.isfinite(low).all() and torch.isfinite(d).all() and torch.isfinite(c).all()
    assert (low.float() - ref).abs().mean().item() < 2.0
