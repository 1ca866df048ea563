"""The inference-only blocks equal their model counterparts (float rounding only).

The fast and export variants of the S/M/L functional steps are model components, tested beside their
references in ``tests/models/test_cost_volume.py`` and ``tests/models/test_upsampling.py``."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from las2.deploy.blocks import FastInstanceNorm, GemmFasterNetBlock, Workspace
from las2.models.layers import FasterNetBlock, instance_norm

CL = torch.channels_last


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
