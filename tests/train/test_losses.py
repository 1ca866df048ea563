"""Loss arithmetic on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from las2.train.losses import (
    disparity_loss,
    endpoint_error,
    feature_alignment_loss,
    masked_loss,
    supervision_mask,
)


def t(values) -> torch.Tensor:
    """1×1×1×N tensor."""
    return torch.tensor(values, dtype=torch.float32).view(1, 1, 1, -1)


def test_supervision_mask_range_and_valid():
    gt = t([0.0, 0.5, 191.9, 192.0, 250.0, float("inf"), float("nan"), 10.0])
    valid = t([1, 1, 1, 1, 1, 1, 1, 0]).bool()
    assert supervision_mask(gt).view(-1).tolist() == [False, True, True, False, False, False, False, True]
    assert supervision_mask(gt, valid).view(-1).tolist() == [False, True, True, False, False, False, False, False]
    assert supervision_mask(gt, max_disp=300).view(-1)[4]


def test_smooth_l1_by_hand():
    # errors 0.5 (quadratic: 0.5·0.25 = 0.125), 2 (linear: 2 − 0.5 = 1.5), 3 masked out -> mean 0.8125
    pred, gt = t([1.5, 4.0, 9.0]), t([1.0, 2.0, 6.0])
    mask = t([1, 1, 0]).bool()
    assert masked_loss(pred, gt, mask).item() == pytest.approx((0.125 + 1.5) / 2)
    assert masked_loss(pred, gt, mask, kind="l1").item() == pytest.approx(1.25)
    # an explicit denominator replaces the pixel count
    assert masked_loss(pred, gt, mask, denom=5.0).item() == pytest.approx((0.125 + 1.5) / 5)


def test_clamped_loss_by_hand_and_gradient():
    # stage 3: Σ M·min(ℓ, τ) / Σ M, τ = 10; L1 errors 4, 25 (clamped to 10), 30 (masked out)
    pred, gt = t([5.0, 30.0, 40.0]), t([1.0, 5.0, 10.0])
    pred.requires_grad_(True)
    mask = t([1, 1, 0]).bool()
    loss = masked_loss(pred, gt, mask, kind="l1", clamp=10.0)
    assert loss.item() == pytest.approx((4 + 10) / 2)
    loss.backward()
    # the clamped pixel and the masked pixel give no gradient; the other one gives sign/ΣM
    assert pred.grad.view(-1).tolist() == pytest.approx([0.5, 0.0, 0.0])


def test_invalid_ground_truth_gives_no_nan():
    pred = t([1.0, 2.0]).requires_grad_(True)
    gt = t([1.5, float("nan")])
    mask = supervision_mask(gt)
    loss = masked_loss(pred, gt, mask)
    loss.backward()
    assert math.isfinite(loss.item()) and torch.isfinite(pred.grad).all()
    assert masked_loss(pred, gt, torch.zeros_like(mask)).item() == 0.0


def test_final_mode_with_aux_weight():
    gt = t([10.0, 20.0])
    mask = torch.ones_like(gt, dtype=torch.bool)
    final, bilinear = t([10.5, 20.5]), t([13.0, 20.0])  # smooth-L1: 0.125 each; 2.5 and 0
    total, parts = disparity_loss([final, bilinear], gt, mask)
    assert total.item() == pytest.approx(0.125)  # the paper's loss: final output only
    total, parts = disparity_loss([final, bilinear], gt, mask, aux_weight=0.5)
    assert parts["aux"].item() == pytest.approx(1.25)
    assert total.item() == pytest.approx(0.125 + 0.5 * 1.25)


def test_sequence_loss_gamma_weights():
    # LAS2-H: [up_3, up_2, up_1, init]; L = smooth_l1(init) + 0.9^0·L1(up_3) + 0.9^1·L1(up_2) + 0.9^2·L1(up_1)
    gt = t([0.0 + 50.0])
    mask = torch.ones_like(gt, dtype=torch.bool)
    preds = [t([51.0]), t([52.0]), t([54.0]), t([58.0])]
    total, parts = disparity_loss(preds, gt, mask, mode="sequence", gamma=0.9)
    expected_init = 8.0 - 0.5
    expected_iters = 1.0 + 0.9 * 2.0 + 0.81 * 4.0
    assert parts["init"].item() == pytest.approx(expected_init)
    assert parts["iters"].item() == pytest.approx(expected_iters)
    assert total.item() == pytest.approx(expected_init + expected_iters)


def test_sequence_loss_with_clamp():
    gt = t([50.0])
    mask = torch.ones_like(gt, dtype=torch.bool)
    preds = [t([51.0]), t([80.0]), t([90.0])]  # L1 1, 30 -> 10; init smooth-L1 39.5 -> 10
    total, _ = disparity_loss(preds, gt, mask, mode="sequence", gamma=0.5, clamp=10.0)
    assert total.item() == pytest.approx(10.0 + 1.0 + 0.5 * 10.0)


def test_feature_alignment_by_hand():
    # two pixels: identical vectors (cos 1) and orthogonal vectors (cos 0) -> 1 − 0.5 = 0.5
    s = torch.tensor([[1.0, 0.0], [0.0, 1.0]]).T.reshape(1, 2, 1, 2)
    tch = torch.tensor([[2.0, 0.0], [1.0, 0.0]]).T.reshape(1, 2, 1, 2)
    assert feature_alignment_loss([s], [tch]).item() == pytest.approx(0.5)
    # opposite vectors: cos −1 -> loss 2; mean over levels
    assert feature_alignment_loss([s, s], [tch, -s]).item() == pytest.approx((0.5 + 2.0) / 2)
    assert feature_alignment_loss([s, s], [tch, -s], levels=[1]).item() == pytest.approx(2.0)
    with pytest.raises(ValueError):
        feature_alignment_loss([s], [tch[..., :1]])


def test_feature_alignment_teacher_gets_no_gradient():
    s = torch.randn(2, 4, 3, 3, requires_grad=True)
    tch = torch.randn(2, 4, 3, 3, requires_grad=True)
    feature_alignment_loss([s], [tch]).backward()
    assert s.grad is not None and tch.grad is None


def test_endpoint_error():
    assert endpoint_error(t([1.0, 5.0, 9.0]), t([2.0, 2.0, 0.0]), t([1, 1, 0]).bool()).item() == pytest.approx(2.0)
