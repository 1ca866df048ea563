"""The regression and context-upsampling variants (components of LAS2-S/M/L) against their references."""

from __future__ import annotations

import pytest
import torch

from las2.models.parts import build_part, part_names
from las2.models.upsampling import (
    context_upsample,
    disparity_regression,
    graph_context_upsample,
    graph_disparity_regression,
    pixel_row_disparity_regression,
    softmax_context_upsample,
)

CL = torch.channels_last


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("rows", [1, 3, 16])
def test_softmax_context_upsample_matches_reference(channels_last, rows):
    torch.manual_seed(0)
    disparity = torch.rand(2, 1, 7, 9) * 150
    logits = torch.randn(2, 9, 28, 36) * 3
    expected = context_upsample(disparity, torch.softmax(logits, dim=1))
    if channels_last:
        logits = logits.contiguous(memory_format=CL)
    out = softmax_context_upsample(disparity, logits, rows_per_chunk=rows)
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-4)


def test_graph_forms_match_reference():
    torch.manual_seed(0)
    disparity = torch.rand(1, 1, 5, 6) * 100
    logits = torch.randn(1, 9, 20, 24) * 3
    expected = context_upsample(disparity, torch.softmax(logits, dim=1))
    torch.testing.assert_close(graph_context_upsample(disparity, logits), expected, rtol=1e-6, atol=1e-4)
    cost = torch.randn(2, 48, 5, 6) * 4
    ref_d, ref_p = disparity_regression(cost)
    d, p = graph_disparity_regression(cost)
    torch.testing.assert_close(d, ref_d, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(p, ref_p, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("mode", part_names("upsample"))
def test_upsampler_modes(mode):
    torch.manual_seed(1)
    disparity = torch.rand(1, 1, 4, 5) * 100
    logits = torch.randn(1, 9, 16, 20).contiguous(memory_format=CL)
    expected = context_upsample(disparity, torch.softmax(logits, dim=1).float())
    out = build_part("upsample", mode)(disparity, logits)
    assert out.dtype == torch.float32 and out.shape == (1, 1, 16, 20)
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-4)
    if mode == "reference":
        assert torch.equal(out, expected)


@pytest.mark.parametrize("mode", part_names("regression"))
def test_soft_argmax_modes(mode):
    torch.manual_seed(2)
    logits = (torch.randn(1, 48, 3, 4) * 4).bfloat16().contiguous(memory_format=CL)
    ref_d, ref_p = disparity_regression(logits.float())
    d, p = build_part("regression", mode)(logits)
    if mode == "reference":  # the model's own: runs in the logits' dtype
        assert d.dtype == torch.bfloat16
        return
    assert d.dtype == p.dtype == torch.float32 and d.shape == (1, 1, 3, 4)
    torch.testing.assert_close(d, ref_d, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(p, ref_p, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("layout", ["plain", "channels_last", "bf16_channels_last"])
def test_pixel_row_regression_matches_reference(layout):
    torch.manual_seed(3)
    logits = torch.randn(2, 48, 5, 7) * 4
    if layout == "bf16_channels_last":
        logits = logits.bfloat16()
    ref_d, ref_p = disparity_regression(logits.float())
    if layout != "plain":
        logits = logits.contiguous(memory_format=CL)
    d, p = pixel_row_disparity_regression(logits)
    assert d.shape == (2, 1, 5, 7) and p.shape == (2, 48, 5, 7) and d.dtype == p.dtype == torch.float32
    assert p.is_contiguous(memory_format=CL)
    torch.testing.assert_close(d, ref_d, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(p, ref_p, rtol=1e-5, atol=1e-6)


def test_slots_hold_the_three_forms_and_refuse_others():
    assert part_names("regression") == ("reference", "pixel_row", "graph")
    assert part_names("upsample") == ("reference", "banded", "graph")
    with pytest.raises(KeyError, match="no part 'bicubic' for slot 'upsample'"):
        build_part("upsample", "bicubic")
    with pytest.raises(KeyError, match="no part 'argmax' for slot 'regression'"):
        build_part("regression", "argmax")
