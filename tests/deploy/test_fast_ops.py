"""The inference-only blocks and functions equal their model counterparts (float rounding only)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from las2.deploy.blocks import FastInstanceNorm, GemmFasterNetBlock, Workspace
from las2.deploy.fast_ops import correlation_band, correlation_inplace, softmax_context_upsample
from las2.models.cost_volume import correlation_volume
from las2.models.layers import FasterNetBlock, instance_norm
from las2.models.upsampling import context_upsample

CL = torch.channels_last


@pytest.mark.parametrize("fn", [correlation_band, correlation_inplace])
@pytest.mark.parametrize("shape", [(2, 8, 5, 64), (1, 40, 6, 20)], ids=["w>D", "w<D"])
@pytest.mark.parametrize("channels_last", [False, True])
def test_correlation_variants_match_model(fn, shape, channels_last):
    torch.manual_seed(0)
    left, right = torch.randn(shape), torch.randn(shape)
    expected = correlation_volume(left, right, 48)
    if channels_last:
        left, right = left.contiguous(memory_format=CL), right.contiguous(memory_format=CL)
    out = fn(left, right, 48)
    assert out.shape == expected.shape
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)
    # zero where x < d, as in the model
    assert out[:, 10, :, :10].abs().max() == 0


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("rows", [1, 3, 16])
def test_softmax_context_upsample_matches_model(channels_last, rows):
    torch.manual_seed(0)
    disparity = torch.rand(2, 1, 7, 9) * 150
    logits = torch.randn(2, 9, 28, 36) * 3
    expected = context_upsample(disparity, torch.softmax(logits, dim=1))
    if channels_last:
        logits = logits.contiguous(memory_format=CL)
    out = softmax_context_upsample(disparity, logits, rows_per_chunk=rows)
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-4)


@pytest.mark.parametrize("dim,ratio", [(48, 4.0), (40, 2.0), (96, 8.0)])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("workspace", [None, Workspace()], ids=["plain", "workspace"])
def test_gemm_fasternet_block_matches_block(dim, ratio, channels_last, workspace, randomize_bn):
    torch.manual_seed(0)
    block = randomize_bn(FasterNetBlock(dim, ratio)).eval()
    fast = GemmFasterNetBlock(block, workspace, min_workspace_elements=0)
    for shape in [(2, dim, 6, 10), (1, dim, 3, 4)]:  # the workspace is reused across sizes
        x = torch.randn(shape)
        expected = block(x)
        xin = x.contiguous(memory_format=CL) if channels_last else x
        with torch.inference_mode():
            out = fast(xin)
        torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)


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


@pytest.mark.parametrize("channels_last", [False, True])
def test_fast_instance_norm_matches(channels_last):
    torch.manual_seed(0)
    x = torch.randn(2, 5, 7, 9) * 3 + 1
    expected = instance_norm(5)(x)
    xin = x.contiguous(memory_format=CL) if channels_last else x
    torch.testing.assert_close(FastInstanceNorm(1e-5)(xin), expected, rtol=1e-5, atol=1e-5)
