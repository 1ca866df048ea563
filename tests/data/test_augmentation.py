"""Augmentation invariants: crops keep images and ground truth aligned; photometric changes leave GT untouched."""

from __future__ import annotations

import numpy as np
import pytest

from las2.data.augmentation import (
    PhotometricConfig,
    photometric,
    random_crop,
    random_scale,
    random_scale_crop,
    random_vflip,
)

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


def _plane_sample(h: int = 40, w: int = 80, d0: float = 6.0, slope: float = 0.05) -> dict:
    """A textured fronto-slanted plane: right(x - d(x)) = left(x) for d(x) = d0 + slope·x."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    disp = d0 + slope * xx
    tex = lambda u: (127 + 100 * np.sin(u / 3.0)).astype(np.uint8)  # noqa: E731
    left = np.dstack([tex(xx + 2 * yy)] * 3)
    # right pixel xr shows the left pixel xl with xl - d(xl) = xr  →  xl = (xr + d0) / (1 - slope)
    right = np.dstack([tex((xx + d0) / (1 - slope) + 2 * yy)] * 3)
    return {"left": left, "right": right, "disparity": disp, "valid": xx % 2 == 0, "nonocc": None,
            "meta": {"name": "plane"}}  # fmt: skip


def test_scale_multiplies_disparity_by_the_horizontal_factor():
    s = _plane_sample()
    for seed in range(6):
        out = random_scale(s, np.random.default_rng(seed), (0.5, 2.0), stretch=0.2)
        h, w = out["left"].shape[:2]
        sy, sx = out["meta"]["scale"]
        assert out["right"].shape == out["left"].shape and out["disparity"].shape == (h, w) == out["valid"].shape
        assert sy == pytest.approx(h / 40) and sx == pytest.approx(w / 80)
        # nearest sampling: every output value is an input value times sx, at the matching position
        xs = (np.arange(w) + 0.5) * 80 / w - 0.5
        expected = (6.0 + 0.05 * np.clip(np.round(xs), 0, 79)) * sx
        np.testing.assert_allclose(out["disparity"][h // 2], expected, atol=0.05 * sx + 1e-4)
        assert out["valid"].dtype == bool and 0.3 < out["valid"].mean() < 0.7
        assert out["nonocc"] is None
    assert s["left"].shape == (40, 80, 3)  # input untouched


def test_scale_keeps_the_result_at_least_min_size():
    s = _plane_sample()
    for seed in range(5):
        out = random_scale(s, np.random.default_rng(seed), (0.25, 0.5), min_size=(32, 64))
        assert out["left"].shape[0] >= 32 and out["left"].shape[1] >= 64
    with pytest.raises(ValueError):
        random_scale(s, np.random.default_rng(0), (2.0, 1.0))


def test_scaled_pair_still_matches():
    """After rescaling, warping the right view by the scaled disparity still reproduces the left view."""
    s = _plane_sample(h=32, w=160)
    out = random_scale(s, np.random.default_rng(3), (1.5, 1.5))
    left, right, disp = (out[k].astype(np.float32) for k in ("left", "right", "disparity"))
    h, w = disp.shape
    xs = np.arange(w)[None, :] - disp
    ok = (xs >= 0) & (xs <= w - 1)
    x0 = np.clip(np.floor(xs).astype(int), 0, w - 2)
    t = xs - x0
    rows = np.arange(h)[:, None]
    warped = (1 - t) * right[rows, x0, 0] + t * right[rows, x0 + 1, 0]
    err = np.abs(warped - left[..., 0])[ok][:, None]
    assert np.median(err) < 12.0  # a misscaled disparity (e.g. not multiplied) gives errors near 60+
    xs_bad = np.arange(w)[None, :] - disp / 1.5
    x0b = np.clip(np.floor(xs_bad).astype(int), 0, w - 2)
    tb = xs_bad - x0b
    warped_bad = (1 - tb) * right[rows, x0b, 0] + tb * right[rows, x0b + 1, 0]
    assert np.median(np.abs(warped_bad - left[..., 0])[ok]) > 3 * np.median(err)


def test_vflip_flips_everything_together():
    s = _coded_sample()
    flipped = [random_vflip(s, np.random.default_rng(seed), 0.5) for seed in range(20)]
    assert {f["meta"]["vflip"] for f in flipped} == {True, False}
    for f in flipped:
        ref = (
            s if not f["meta"]["vflip"] else {k: s[k][::-1] for k in ("left", "right", "disparity", "valid", "nonocc")}
        )
        for key in ("left", "right", "disparity", "valid", "nonocc"):
            np.testing.assert_array_equal(f[key], ref[key], err_msg=key)
        np.testing.assert_array_equal(f["disparity"] % 1000, f["left"][..., 0])


def _textured_sample(h: int, w: int, seed: int, gray: bool = False, dense: bool = True) -> dict:
    """Noise images (every resize coefficient shows) with position-coded ground truth, optional maps absent."""
    rng = np.random.default_rng(seed)
    shape = (h, w) if gray else (h, w, 3)
    yy, xx = np.mgrid[0:h, 0:w]
    disparity = (yy * 1000 + xx).astype(np.float32)
    if not dense:
        disparity[::3] = np.nan
    return {
        "left": rng.integers(0, 256, shape, dtype=np.uint8),
        "right": rng.integers(0, 256, shape, dtype=np.uint8),
        "disparity": disparity,
        "valid": None if not dense else (xx + yy) % 3 != 0,
        "nonocc": xx % 2 == 0,
        "disparity_right": disparity + 0.5,
        "meta": {"name": "noise"},
    }


@pytest.mark.parametrize("gray", [False, True])
def test_fused_scale_crop_equals_the_three_steps(gray):
    """random_scale_crop = random_crop ∘ random_vflip ∘ random_scale (min_size = crop): the same draws, the same
    ground truth and meta, images within one grey level."""
    crop = (48, 96)
    cases = [((0.7, 1.4), 0.1, 0.5), ((0.5, 2.0), 0.0, 0.0), ((1.0, 1.0), 0.0, 1.0), ((0.2, 0.3), 0.2, 0.3)]
    checked_flips, differing = set(), []
    for k, (scale, stretch, vflip) in enumerate(cases):
        for seed in range(6):
            s = _textured_sample(70 + 7 * k, 150 + 11 * seed, seed, gray=gray, dense=seed % 2 == 0)
            rng = np.random.default_rng(seed)
            ref_rng = np.random.default_rng(seed)
            ref = random_scale(s, ref_rng, scale, stretch, min_size=crop)
            if vflip > 0:
                ref = random_vflip(ref, ref_rng, vflip)
            ref = random_crop(ref, crop, ref_rng)
            got = random_scale_crop(s, rng, crop, scale, stretch, vflip)
            assert got["meta"] == ref["meta"], (k, seed)
            checked_flips.add(ref["meta"].get("vflip"))
            for key in ("left", "right", "disparity", "valid", "nonocc", "disparity_right"):
                assert got[key].shape == ref[key].shape and got[key].dtype == ref[key].dtype, key
                if key in ("left", "right"):  # PIL's fixed-point rounding may differ by one grey level
                    diff = np.abs(got[key].astype(int) - ref[key].astype(int))
                    assert diff.max() <= 1 and (diff > 0).mean() < 0.05, (key, k, seed, (diff > 0).mean())
                    differing.append((diff > 0).mean())
                else:
                    np.testing.assert_array_equal(got[key], ref[key], err_msg=f"{key} case {k} seed {seed}")
            assert rng.random() == ref_rng.random()  # the same numbers were drawn
    assert checked_flips >= {True, False, None}
    assert np.mean(differing) < 0.01  # about 0.3 % of the pixels of noise images are one grey level apart
    assert s["left"].shape[:2] == (70 + 21, 150 + 55)  # the input is untouched
