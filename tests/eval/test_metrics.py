import math

import numpy as np
import pytest
import torch

from las2.errors import InputError
from las2.eval.metrics import bad, d1, epe, image_stats

GT = np.array([[10.0, 20.0, 100.0], [50.0, 0.0, np.inf]], dtype=np.float32)
PRED = np.array([[10.5, 22.0, 104.0], [54.0, 7.0, 3.0]], dtype=np.float32)
# errors on the finite, positive GT pixels: 0.5, 2.0, 4.0, 4.0 (the 0 and inf GT pixels are not scored)


def test_epe_default_mask_ignores_zero_and_inf_gt():
    assert epe(PRED, GT) == pytest.approx((0.5 + 2.0 + 4.0 + 4.0) / 4)


def test_bad_is_strictly_greater_and_in_percent():
    assert bad(PRED, GT, threshold=1.0) == pytest.approx(75.0)
    assert bad(PRED, GT, threshold=2.0) == pytest.approx(50.0)  # the 2.0 px error is not > 2
    assert bad(PRED, GT, threshold=4.0) == pytest.approx(0.0)


def test_d1_needs_both_3px_and_5_percent():
    # 4 px at gt=100 is 4 % (not an outlier); 4 px at gt=50 is 8 % (outlier); others below 3 px
    assert d1(PRED, GT) == pytest.approx(25.0)
    # a ">3 px only" rule would give 50 % here: make sure we are not computing that
    assert bad(PRED, GT, threshold=3.0) == pytest.approx(50.0)


def test_explicit_mask_selects_pixels():
    mask = np.array([[True, False, True], [False, False, False]])
    assert epe(PRED, GT, mask) == pytest.approx((0.5 + 4.0) / 2)
    assert bad(PRED, GT, mask, 1.0) == pytest.approx(50.0)
    assert d1(PRED, GT, mask) == pytest.approx(0.0)


def test_mask_never_scores_non_finite_gt():
    mask = np.ones_like(GT, dtype=bool)
    # the inf GT pixel is dropped even though the mask includes it; the 0 GT pixel (error 7) is kept
    assert epe(PRED, GT, mask) == pytest.approx((0.5 + 2.0 + 4.0 + 4.0 + 7.0) / 5)


def test_empty_mask_gives_nan():
    mask = np.zeros_like(GT, dtype=bool)
    assert math.isnan(epe(PRED, GT, mask))
    assert math.isnan(bad(PRED, GT, mask, 1.0))
    assert math.isnan(d1(PRED, GT, mask))


def test_non_finite_prediction_is_an_outlier():
    pred = PRED.copy()
    pred[0, 0] = np.nan
    assert bad(pred, GT, threshold=1.0) == pytest.approx(100.0)
    assert epe(pred, GT) == math.inf


def test_ground_truth_against_itself_is_zero():
    assert epe(GT, GT) == 0.0
    assert bad(GT, GT, threshold=0.5) == 0.0
    assert d1(GT, GT) == 0.0


def test_torch_tensors_and_batched_shapes():
    p = torch.from_numpy(PRED)[None, None]
    g = torch.from_numpy(GT)[None, None]
    assert epe(p, g) == pytest.approx(epe(PRED, GT))
    # 1×1×H×W prediction against H×W GT is squeezed
    assert d1(p, GT) == pytest.approx(25.0)


def test_shape_mismatch_raises():
    with pytest.raises(InputError):
        epe(PRED[:, :2], GT)


def test_image_stats_counts():
    s = image_stats(PRED, GT, thresholds=(1.0, 3.0))
    assert s.n == 4
    assert s.abs_err_sum == pytest.approx(10.5)
    assert s.bad_counts == {1.0: 3, 3.0: 2}
    assert s.d1_count == 1
    assert s.epe == pytest.approx(epe(PRED, GT))
    assert s.bad(1.0) == pytest.approx(75.0)
    assert s.d1 == pytest.approx(25.0)


def test_discontinuity_band_marks_pixels_near_depth_jumps_only():
    from las2.eval.metrics import discontinuity_band

    gt = np.full((9, 16), 8.0, np.float32)
    gt[:, 8:] = 12.0  # a 4 px jump between x = 7 and 8
    band = discontinuity_band(gt, radius=2)
    # the two pixels beside the jump (x = 7, 8), each widened by 2 px
    assert band[:, 5:11].all() and not band[:, :5].any() and not band[:, 11:].any()
    assert not discontinuity_band(gt, jump=4.0).any()  # a jump must exceed the threshold
    assert discontinuity_band(gt, radius=0)[:, 7:9].all() and discontinuity_band(gt, radius=0).sum() == 18
    slope = np.tile(np.arange(16, dtype=np.float32), (9, 1))  # 1 px per pixel: smooth, no discontinuity
    assert not discontinuity_band(slope).any()
    sparse = gt.copy()
    sparse[:, 7] = 0.0  # unknown between the two sides: neighbours are not both measured, no jump
    assert not discontinuity_band(sparse).any()
    valid = np.ones_like(gt, bool)
    valid[:, 8] = False
    assert not discontinuity_band(gt, valid).any()
