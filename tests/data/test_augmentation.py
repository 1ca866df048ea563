"""Augmentation invariants: crops keep images and ground truth aligned; photometric changes leave GT untouched."""

from __future__ import annotations

import numpy as np
import pytest

from las2.data.augmentation import PhotometricConfig, StereoAugmentation, photometric, random_crop

_IDENTITY = dict(brightness=(1, 1), contrast=(1, 1), saturation=(1, 1), hue=(0, 0), gamma=None, blur_prob=0.0,
                 asymmetric_prob=0.0)  # fmt: skip


def _coded_sample(h: int = 40, w: int = 60) -> dict:
    """Every map encodes the pixel position, so any misalignment after a crop is visible."""
    yy, xx = np.mgrid[0:h, 0:w]
    code = (yy * 1000 + xx).astype(np.float32)
    left = np.dstack([xx % 256, yy % 256, (xx + yy) % 256]).astype(np.uint8)
    right = np.dstack([yy % 256, xx % 256, (2 * xx) % 256]).astype(np.uint8)
    return {
        "left": left,
        "right": right,
        "disparity": code,
        "valid": (xx + yy) % 3 != 0,
        "nonocc": xx % 2 == 0,
        "meta": {"name": "coded"},
    }


def test_crop_keeps_alignment():
    s = _coded_sample()
    for seed in range(10):
        out = random_crop(s, (16, 24), np.random.default_rng(seed))
        y0, x0, ch, cw = out["meta"]["crop"]
        assert (ch, cw) == (16, 24) and out["meta"]["pad"] == (0, 0)
        for key in ("left", "right", "disparity", "valid", "nonocc"):
            assert out[key].shape[:2] == (16, 24)
            np.testing.assert_array_equal(out[key], s[key][y0 : y0 + 16, x0 : x0 + 24], err_msg=key)
        # image and GT still describe the same pixels
        np.testing.assert_array_equal(out["disparity"] % 1000, out["left"][..., 0])
    assert s["left"].shape == (40, 60, 3)  # input untouched


def test_crop_offsets_vary_and_are_reproducible():
    s = _coded_sample()
    a = [random_crop(s, (16, 24), np.random.default_rng(k))["meta"]["crop"] for k in range(20)]
    b = [random_crop(s, (16, 24), np.random.default_rng(k))["meta"]["crop"] for k in range(20)]
    assert a == b and len(set(a)) > 5


def test_crop_pads_small_images_as_invalid():
    s = _coded_sample(20, 30)
    out = random_crop(s, (32, 48), np.random.default_rng(0))
    assert out["left"].shape == (32, 48, 3) and out["meta"]["pad"] == (12, 18)
    assert out["meta"]["crop"] == (0, 0, 32, 48)
    np.testing.assert_array_equal(out["disparity"][:20, :30], s["disparity"])
    np.testing.assert_array_equal(out["valid"][:20, :30], s["valid"])
    for key in ("valid", "nonocc"):
        assert not out[key][20:].any() and not out[key][:, 30:].any()
    assert (out["disparity"][20:] == 0).all() and (out["left"][:, 30:] == 0).all()
    # mixed: taller than the crop, narrower than it
    out = random_crop(_coded_sample(50, 30), (32, 48), np.random.default_rng(1))
    assert out["meta"]["pad"] == (0, 18) and not out["valid"][:, 30:].any()


def test_crop_without_ground_truth():
    s = dict(_coded_sample(), disparity=None, valid=None, nonocc=None)
    out = random_crop(s, (16, 24), np.random.default_rng(0))
    assert out["disparity"] is None and out["valid"] is None and out["left"].shape == (16, 24, 3)


def test_photometric_leaves_ground_truth_untouched():
    s = _coded_sample()
    gt = {k: s[k].copy() for k in ("disparity", "valid", "nonocc")}
    for seed in range(5):
        out = photometric(s, np.random.default_rng(seed), PhotometricConfig())
        for k, v in gt.items():
            np.testing.assert_array_equal(out[k], v)
        assert out["left"].dtype == np.uint8 and out["left"].shape == s["left"].shape
    changed = [not np.array_equal(photometric(s, np.random.default_rng(k))["left"], s["left"]) for k in range(5)]
    assert all(changed)


def test_photometric_identity_and_brightness():
    s = _coded_sample()
    same = photometric(s, np.random.default_rng(0), PhotometricConfig(**_IDENTITY))
    np.testing.assert_array_equal(same["left"], s["left"])
    cfg = PhotometricConfig(**{**_IDENTITY, "brightness": (0.5, 0.5)})
    half = photometric(s, np.random.default_rng(0), cfg)
    np.testing.assert_allclose(half["left"].astype(float), s["left"] * 0.5, atol=0.51)


def test_hue_and_saturation_keep_grey():
    grey = np.dstack([np.tile(np.arange(0, 250, 5, dtype=np.uint8), (4, 1))] * 3)
    s = {"left": grey, "right": grey, "disparity": None, "valid": None, "nonocc": None, "meta": {}}
    cfg = PhotometricConfig(**{**_IDENTITY, "hue": (0.3, 0.3), "saturation": (1.6, 1.6)})
    out = photometric(s, np.random.default_rng(0), cfg)
    assert np.abs(out["left"].astype(int) - grey).max() <= 1


def test_gamma_and_blur():
    s = _coded_sample()
    cfg = PhotometricConfig(**{**_IDENTITY, "gamma": (1.5, 1.5)})
    out = photometric(s, np.random.default_rng(0), cfg)
    expect = 255 * (s["left"] / 255.0) ** 1.5
    assert np.abs(out["left"] - expect).max() <= 0.51
    yy, xx = np.mgrid[0:40, 0:60]
    checker = np.dstack([((xx // 2 + yy // 2) % 2) * 200] * 3).astype(np.uint8)
    s = dict(s, left=checker, right=checker)
    cfg = PhotometricConfig(**{**_IDENTITY, "blur_prob": 1.0, "blur_sigma": (2.0, 2.0)})
    blurred = photometric(s, np.random.default_rng(0), cfg)["left"].astype(float)
    assert blurred.std() < 0.3 * checker.std()
    assert abs(blurred.mean() - checker.mean()) < 3  # a normalised kernel keeps the mean
    weak = PhotometricConfig(**{**_IDENTITY, "blur_prob": 1.0, "blur_sigma": (0.1, 0.1)})
    np.testing.assert_array_equal(photometric(s, np.random.default_rng(0), weak)["left"], checker)


def test_symmetric_and_asymmetric_views():
    s = _coded_sample()
    s["right"] = s["left"].copy()
    sym = photometric(s, np.random.default_rng(3), PhotometricConfig(asymmetric_prob=0.0))
    np.testing.assert_array_equal(sym["left"], sym["right"])
    asym = photometric(s, np.random.default_rng(3), PhotometricConfig(asymmetric_prob=1.0))
    assert asym["meta"]["photometric"]["asymmetric"]
    assert not np.array_equal(asym["left"], asym["right"])


def test_stereo_augmentation_reproducible():
    aug = StereoAugmentation((16, 24), PhotometricConfig())
    s = _coded_sample()
    a = aug(s, np.random.default_rng([0, 0, 7]))
    b = aug(s, np.random.default_rng([0, 0, 7]))
    for k in ("left", "right", "disparity", "valid"):
        np.testing.assert_array_equal(a[k], b[k])
    y0, x0, _, _ = a["meta"]["crop"]
    np.testing.assert_array_equal(a["disparity"], s["disparity"][y0 : y0 + 16, x0 : x0 + 24])


@pytest.mark.parametrize("size", [(384, 768)])
def test_default_crop_size(size):
    assert StereoAugmentation().crop_size == size
