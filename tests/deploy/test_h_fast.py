"""LAS2-H's CPU-inference components (las2.deploy.h_fast, PixelRowEncoding) against the reference components."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

import las2
from las2.deploy.h_fast import FusedUpdateBlock
from las2.deploy.inference import InferenceOptions, optimize_for_inference
from las2.models.cost_volume import groupwise_correlation, groupwise_volume_pixels
from las2.models.lookup import GridSampleEncoding, PixelRowEncoding
from las2.models.update import UpdateBlock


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


def test_pixel_row_encoding_matches_the_reference_encoding():
    """Aggregation input and lookup of the CPU-inference encoding equal the reference's (rows = permuted maps)."""
    g = torch.Generator().manual_seed(2)
    b, h, w = 2, 3, 16
    left = torch.randn(b, 40, h, w, generator=g).contiguous(memory_format=torch.channels_last)
    right = torch.randn(b, 40, h, w, generator=g).contiguous(memory_format=torch.channels_last)
    disp = torch.rand(b, 1, h, w, generator=g) * 60 - 6  # beyond both ends: zero padding
    columns = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w).expand(b, 1, h, w)
    taps = torch.linspace(-4, 4, 9).view(1, 1, 9, 1)
    results = []
    for encoding in (GridSampleEncoding(), PixelRowEncoding()):
        volume = encoding.correlate(left, right, 48, 8)
        pyramid = encoding.pyramid(volume, left, right, 2, 4)
        results.append((encoding.cost(volume), pyramid.lookup(disp, columns, taps)))
    (ref_cost, ref_lookup), (cost, rows) = results
    torch.testing.assert_close(cost, ref_cost, atol=1e-6, rtol=1e-5)
    assert rows.shape == (b * h * w, 162)
    torch.testing.assert_close(rows, ref_lookup.permute(0, 2, 3, 1).reshape(-1, 162), atol=1e-5, rtol=1e-5)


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


def test_fused_update_block_is_the_update_block(model_h):
    """One step of the fused block (rows, hoisted context, merged gates) against the reference block."""
    block = copy.deepcopy(model_h.update_block).eval()
    fused = FusedUpdateBlock(block)
    g = torch.Generator().manual_seed(4)
    b, h, w = 1, 5, 7
    cl = torch.channels_last
    hidden = torch.tanh(torch.randn(b, 64, h, w, generator=g)).contiguous(memory_format=cl)
    inp = torch.relu(torch.randn(b, 64, h, w, generator=g)).contiguous(memory_format=cl)
    lookup = torch.randn(b, 162, h, w, generator=g)
    disp = torch.rand(b, 1, h, w, generator=g) * 20
    att = torch.rand(b, 1, h, w, generator=g)
    with torch.no_grad():
        ref_h, ref_mask, ref_delta = block(hidden, block.context(inp), lookup, disp, att)
        rows = lookup.permute(0, 2, 3, 1).reshape(-1, 162)
        for need_mask in (True, False):
            new_h, mask, delta = fused(hidden, fused.context(inp), rows, disp, att, need_mask=need_mask)
            torch.testing.assert_close(new_h, ref_h, atol=1e-5, rtol=1e-4)
            torch.testing.assert_close(delta, ref_delta, atol=1e-5, rtol=1e-4)
            if need_mask:
                torch.testing.assert_close(mask, ref_mask, atol=1e-5, rtol=1e-4)
            else:
                assert mask is None
        with torch.autocast("cpu", dtype=torch.bfloat16):  # plain merged-gate operations under autocast
            context = fused.context(inp)
            assert isinstance(context, torch.Tensor)
            low_h, _, low_delta = fused(hidden, context, rows, disp, att)
    assert (low_h.float() - ref_h).abs().max().item() < 0.1
    assert (low_delta.float() - ref_delta).abs().max().item() < 0.5


@pytest.mark.parametrize("iters", [1, 3])
def test_fast_h_matches_model(model_h, iters):
    torch.manual_seed(iters)
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    fast = optimize_for_inference(model_h)
    slow = optimize_for_inference(model_h, fast_h=False)
    assert isinstance(fast.model.update_block, FusedUpdateBlock)
    assert isinstance(fast.model.encoding, PixelRowEncoding)
    assert isinstance(slow.model.update_block, UpdateBlock) and type(slow.model.encoding) is GridSampleEncoding
    assert isinstance(model_h.update_block, UpdateBlock)  # the original keeps its reference components
    with torch.inference_mode():
        ref = model_h(left, right, iters=iters, test_mode=True)
        out = fast(left, right, iters=iters)
        d, c = fast.infer(left, right, iters=iters)
        ref_d, ref_c = model_h.infer(left, right, iters=iters)
        twice = fast(left, right, iters=iters)  # per-pass buffers, same result
        plain = slow(left, right, iters=iters)
    assert (out - ref).abs().max().item() <= 1e-3
    assert (plain - ref).abs().max().item() <= 1e-3
    assert (d - ref_d).abs().max().item() <= 1e-3 and (c - ref_c).abs().max().item() <= 1e-4
    assert torch.equal(out, twice)


def test_components_are_swapped_once(model_h):
    fast = optimize_for_inference(model_h)
    with pytest.raises(ValueError, match="already runs inference components"):
        fast.model.use_inference_components(InferenceOptions())


def test_autocast_runs_the_plain_operations(model_h):
    """Under bf16 autocast the fused step runs its plain merged-gate operations (its GEMMs write into fixed-dtype
    buffers); outputs stay close."""
    left, right = torch.rand(1, 3, 64, 128) * 255, torch.rand(1, 3, 64, 128) * 255
    fast = optimize_for_inference(model_h)
    with torch.inference_mode():
        ref = fast(left, right, iters=2)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = fast(left, right, iters=2)
            d, c = fast.infer(left, right, iters=2)
    assert torch.isfinite(low).all() and torch.isfinite(d).all() and torch.isfinite(c).all()
    assert (low.float() - ref).abs().mean().item() < 2.0
