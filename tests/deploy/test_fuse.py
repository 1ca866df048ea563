"""BatchNorm folding: exact per layer, and LAS2-S still reproduces the reference disparity."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from las2.deploy.fuse import count_batchnorms, fold_batchnorm, fold_conv_bn


@pytest.mark.parametrize(
    "conv",
    [
        nn.Conv2d(6, 8, 3, 1, 1, bias=False),
        nn.Conv2d(6, 8, 3, 2, 1, bias=True),
        nn.Conv2d(8, 8, 5, 1, 2, groups=8),
        nn.ConvTranspose2d(6, 8, 4, 2, 1, bias=False),
        nn.ConvTranspose2d(6, 8, 3, 2, 1, output_padding=1, groups=2),
    ],
    ids=["conv", "conv-bias", "depthwise", "deconv", "deconv-grouped"],
)
def test_fold_conv_bn_matches_conv_then_bn(conv, randomize_bn):
    torch.manual_seed(0)
    pair = randomize_bn(nn.Sequential(conv, nn.BatchNorm2d(8))).eval()
    x = torch.randn(2, conv.in_channels, 9, 11)
    expected = pair(x)
    folded = fold_conv_bn(copy.deepcopy(conv), pair[1])
    assert folded.bias is not None
    torch.testing.assert_close(folded(x), expected, rtol=1e-5, atol=1e-5)


def test_fold_batchnorm_removes_all_bn_and_keeps_output(model_s):
    folded = copy.deepcopy(model_s)
    n = fold_batchnorm(folded)
    assert n == count_batchnorms(model_s) == 40
    assert count_batchnorms(folded) == 0
    x = torch.rand(1, 3, 64, 256) * 255
    y = torch.rand(1, 3, 64, 256) * 255
    with torch.inference_mode():
        diff = (folded(x, y, test_mode=True) - model_s(x, y, test_mode=True)).abs().max().item()
    assert diff <= 1e-3


def test_fold_batchnorm_refuses_training_mode():
    with pytest.raises(ValueError, match="eval"):
        fold_batchnorm(nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4)).train())


def test_folded_s_reproduces_reference_vectors(reference_s):
    model, vectors = reference_s
    folded = copy.deepcopy(model)
    fold_batchnorm(folded)
    with torch.inference_mode():
        disp = folded(vectors["left"].float(), vectors["right"].float(), test_mode=True)
    assert (disp - vectors["test_disp"]).abs().max().item() <= 1e-3
