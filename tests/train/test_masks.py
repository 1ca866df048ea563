"""Pseudo-label masks on constructed cases."""

from __future__ import annotations

import numpy as np
import pytest

from las2.train import masks as M


def test_warp_samples_right_disparity_at_x_minus_d():
    d_right = np.tile(np.arange(10, dtype=np.float32), (2, 1))  # D_R(x) = x
    d_left = np.full((2, 10), 2.5, np.float32)
    warped, inside = M.warp_right_to_left(d_right, d_left)
    # x − 2.5 for x = 3..9 lies inside; the linear interpolation of D_R(x) = x gives x − 2.5
    assert inside[0].tolist() == [False] * 3 + [True] * 7
    np.testing.assert_allclose(warped[0, 3:], np.arange(3, 10) - 2.5, atol=1e-6)
    assert np.isnan(warped[0, :3]).all()


def test_lr_mask_keeps_consistent_and_drops_inconsistent():
    d_left = np.full((3, 12), 2.0, np.float32)
    d_right = np.full((3, 12), 2.0, np.float32)
    d_right[:, 5] = 4.0  # left pixels x = 7 look at x − 2 = 5 -> |2 − 4| = 2 ≥ 1
    d_right[:, 6] = 2.9  # left pixels x = 8 -> |2 − 2.9| = 0.9 < 1
    keep = M.lr_consistency_mask(d_left, d_right, threshold=1.0)
    assert keep[:, :2].sum() == 0  # matches outside the right image
    assert not keep[:, 7].any() and keep[:, 8].all()
    assert keep.sum() == 3 * (12 - 2 - 1)
    d_left[0, 9] = np.nan
    assert not M.lr_consistency_mask(d_left, d_right)[0, 9]


def test_lr_mask_on_a_synthetic_pair_with_exact_disparities():
    from las2.data.synthetic import render_pair

    s = render_pair(3, 64, 128, return_right_disparity=True)
    keep = M.lr_consistency_mask(s["disparity"], s["disparity_right"])
    nonocc = s["nonocc"]
    # exact disparities agree on visible pixels and disagree (or leave the view) on most occluded ones
    assert keep[nonocc].mean() > 0.97
    assert keep[~nonocc].mean() < 0.5


def test_erode_3x3():
    mask = np.ones((5, 5), bool)
    mask[2, 2] = False
    out = M.erode(mask, 3)
    assert (~out).sum() == 9 and not out[1:4, 1:4].any()
    # outside the image counts as kept: a full mask stays full
    assert M.erode(np.ones((4, 4), bool), 3).all()


def test_gradient_l1():
    a = np.tile(np.arange(5, dtype=np.float32) * 2, (3, 1))  # ∂x = 2, ∂y = 0
    np.testing.assert_allclose(M.gradient_l1(a), 2.0)


def test_edge_mask_drops_disparity_edge_without_image_edge():
    h, w = 20, 40
    disp = np.full((h, w), 10.0, np.float32)
    disp[:, 20:] = 30.0  # a disparity step at x = 19 | 20
    image = np.zeros((h, w, 3), np.uint8)
    image[:, :, :] = 100
    image[:, 30:] = 200  # an image edge elsewhere (x = 29 | 30): no disparity edge there
    keep = M.edge_mask(disp, image, percentile=90, erosion=1)
    # dropped: high disparity gradient (> P90) where the image gradient is low (< P90)
    assert not keep[:, 19].any() and not keep[:, 20].any()
    assert keep[:, :18].all() and keep[:, 22:].all()
    eroded = M.edge_mask(disp, image, percentile=90, erosion=3)
    assert not eroded[1:-1, 18].any() and not eroded[1:-1, 21].any() and eroded[:, 23:].all()


def test_edge_mask_keeps_disparity_edge_supported_by_image_edge():
    h, w = 20, 40
    disp = np.full((h, w), 10.0, np.float32)
    disp[:, 20:] = 30.0
    image = np.full((h, w, 3), 50, np.uint8)
    image[:, 20:] = 220  # the image edge coincides with the disparity edge
    keep = M.edge_mask(disp, image, percentile=90, erosion=3)
    assert keep.all()


def test_sky_heuristic_finds_a_bright_smooth_far_region_touching_the_top():
    h, w = 40, 60
    image = np.zeros((h, w, 3), np.uint8)
    image[:15] = (150, 190, 240)  # smooth light-blue sky
    rng = np.random.default_rng(0)
    image[15:] = rng.integers(0, 255, (h - 15, w, 3))  # textured ground
    disp = np.full((h, w), 20.0, np.float32)
    disp[:15] = 0.3
    keep = M.sky_mask_heuristic(image, disp)
    assert not keep[:12].any()  # the sky (minus the 5×5 texture window at its lower border)
    assert keep[18:].all()
    # a bright smooth far region that does not touch the top row is not sky
    image2 = np.roll(image, 20, axis=0)
    image2[:20] = rng.integers(0, 255, (20, w, 3))
    disp2 = np.roll(disp, 20, axis=0)
    disp2[:20] = 20.0
    assert M.sky_mask_heuristic(image2, disp2).all()
    # near (large disparity) smooth bright pixels at the top are kept
    assert M.sky_mask_heuristic(image, np.full((h, w), 20.0, np.float32)).all()


def test_box_mean():
    a = np.arange(25, dtype=np.float32).reshape(5, 5)
    np.testing.assert_allclose(M.box_mean(a, 3)[2, 2], a[1:4, 1:4].mean())


@pytest.mark.parametrize("fraction", [0.0, 0.25, 1.0])
def test_kept_fraction(fraction):
    mask = np.zeros(100, bool)
    mask[: int(fraction * 100)] = True
    assert M.kept_fraction(mask) == pytest.approx(fraction)


def test_disparity_edge_mask_drops_depth_edges_on_a_flat_image():
    disp = np.full((20, 40), 10.0, np.float32)
    disp[:, 20:] = 30.0  # one vertical depth edge, the image has none
    keep = M.disparity_edge_mask(disp, percentile=90.0, erosion=3)
    assert not keep[:, 19:21].any()  # the edge and its neighbours are dropped
    assert keep[:, :17].all() and keep[:, 24:].all()  # far from it all is kept
    image = np.full((20, 40, 3), 128, np.uint8)
    # the paper's M_edge keeps the same edge here: the image gradient is low, so the edge counts as a teacher blur
    assert not M.edge_mask(disp, image)[:, 19:21].any()
    image[:, 20:] = 10  # an image edge at the depth edge: M_edge keeps it, the disparity rule still drops it
    assert M.edge_mask(disp, image)[:, 19:21].all()
    assert not M.disparity_edge_mask(disp)[:, 19:21].any()


def test_agreement_mask():
    a = np.array([[1.0, 2.0, np.nan, 5.0]], np.float32)
    b = np.array([[1.5, 3.5, 1.0, np.inf]], np.float32)
    assert M.agreement_mask(a, b, tolerance=1.0).tolist() == [[True, False, False, False]]
    assert M.agreement_mask(a, b, tolerance=2.0).tolist() == [[True, True, False, False]]
    with pytest.raises(ValueError, match="shapes differ"):
        M.agreement_mask(a, b[:, :3])
