"""Procedural stereo scenes: exact ground truth (warp proof), occlusions, determinism, dataset wrapper."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from las2.data.synthetic import SyntheticStereoDataset, default_max_disparity, render_pair, sample_seed


def _warp(right: np.ndarray, disp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """right sampled at (x - d, y), linear along the row; and where that position is inside the image."""
    h, w = disp.shape
    xr = np.arange(w)[None, :] - disp.astype(np.float64)
    inside = (xr >= 0) & (xr <= w - 1)
    x0 = np.clip(np.floor(xr).astype(int), 0, w - 1)
    x1 = np.clip(x0 + 1, 0, w - 1)
    f = (xr - x0)[..., None]
    rows = np.arange(h)[:, None]
    return right[rows, x0] * (1 - f) + right[rows, x1] * f, inside


def _warp_mae(s: dict, mask: np.ndarray) -> float:
    warped, inside = _warp(s["right"].astype(np.float64), s["disparity"])
    err = np.abs(warped - s["left"]).mean(axis=2)
    return float(err[mask & inside].mean())


def test_contract():
    s = render_pair(3, 64, 128)
    assert s["left"].dtype == np.uint8 and s["left"].shape == (64, 128, 3)
    assert s["right"].dtype == np.uint8 and s["right"].shape == (64, 128, 3)
    assert s["disparity"].dtype == np.float32 and s["disparity"].shape == (64, 128)
    assert s["nonocc"].dtype == bool and s["valid"].dtype == bool and s["valid"].all()
    assert s["meta"]["dataset"] == "synthetic" and s["meta"]["max_disparity"] == default_max_disparity(128)
    assert np.isfinite(s["disparity"]).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warp_proof_full_size(seed):
    """Warping the right view by the GT reproduces the left view on non-occluded pixels (< 1 grey level)."""
    s = render_pair(seed, 384, 768)
    mae = _warp_mae(s, s["nonocc"])
    assert mae < 1.0, mae
    # the same warp with a wrong disparity is far off: the check has teeth
    wrong = dict(s, disparity=s["disparity"] * 1.1 + 1)
    assert _warp_mae(wrong, s["nonocc"]) > 5 * mae
    # occluded pixels do not match (their point is hidden in the right view)
    occluded = ~s["nonocc"] & _warp(s["right"], s["disparity"])[1]
    assert _warp_mae(s, occluded) > 5 * mae


def test_disparity_range_scales_with_width():
    for w in (96, 192):
        dmax = default_max_disparity(w)
        ds = [render_pair(sample_seed(7, i), 48, w)["disparity"] for i in range(6)]
        lo, hi = min(d.min() for d in ds), max(d.max() for d in ds)
        assert lo >= 0 and hi <= dmax + 1e-3
        assert lo < 0.1 * dmax and hi > 0.7 * dmax  # the range is actually covered
    assert default_max_disparity(768) == 192


def test_left_right_disparity_consistency():
    """For non-occluded pixels the right-view disparity at x - d equals d (same surface point)."""
    s = render_pair(11, 96, 192, return_right_disparity=True)
    d, dr = s["disparity"], s["disparity_right"]
    h, w = d.shape
    xr = np.rint(np.arange(w)[None, :] - d).astype(int)
    ok = s["nonocc"] & (xr >= 0) & (xr < w)
    rows = np.nonzero(ok)[0]
    diff = np.abs(dr[rows, xr[ok]] - d[ok])
    assert np.median(diff) < 0.2 and np.mean(diff < 1.0) > 0.95


def test_left_border_is_occluded():
    s = render_pair(5, 64, 128)
    x = np.arange(128)[None, :]
    assert not s["nonocc"][(x - s["disparity"]) < 0].any()


def test_deterministic_and_seed_dependent():
    a, b, c = render_pair(42, 48, 96), render_pair(42, 48, 96), render_pair(43, 48, 96)
    for k in ("left", "right", "disparity", "nonocc"):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["left"], c["left"])


def test_texture_sources(tmp_path):
    for kind in ("procedural", "photo"):
        s = render_pair(1, 48, 96, textures=kind)
        assert s["left"].std() > 5
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (80, 80, 3), dtype=np.uint8)).save(tmp_path / "mine.png")
    s = render_pair(1, 48, 96, textures="photo", texture_dir=tmp_path)
    assert s["left"].shape == (48, 96, 3)
    with pytest.raises(ValueError):
        render_pair(1, 48, 96, textures="nope")


def test_noise_option():
    clean, noisy = render_pair(9, 48, 96), render_pair(9, 48, 96, noise_sigma=4.0)
    np.testing.assert_array_equal(clean["disparity"], noisy["disparity"])
    diff = noisy["left"].astype(float) - clean["left"]
    assert 2.0 < diff.std() < 6.0


def test_dataset_wrapper():
    ds = SyntheticStereoDataset(5, 32, 64, seed=3)
    assert len(ds) == 5
    a, b = ds[2], ds[2]
    np.testing.assert_array_equal(a["left"], b["left"])
    assert not np.array_equal(ds[1]["left"], a["left"])
    assert a["meta"]["index"] == 2
    np.testing.assert_array_equal(ds[-1]["left"], ds[4]["left"])
    with pytest.raises(IndexError):
        ds[5]


def _hard_scenes(kind: str, n: int = 2, limit: int = 80):
    found = []
    for seed in range(limit):
        s = render_pair(seed, 96, 192, hard_cases=True, return_right_disparity=True)
        if kind in s["meta"]["hard_cases"]:
            found.append(s)
            if len(found) == n:
                break
    assert found, f"no {kind} scene among {limit} seeds"
    return found


def test_hard_cases_are_opt_in():
    plain = render_pair(5, 64, 128)
    assert plain["meta"]["hard_cases"] == []
    hard = render_pair(5, 64, 128, hard_cases=True)
    kinds = {k for seed in range(40) for k in render_pair(seed, 64, 128, hard_cases=True)["meta"]["hard_cases"]}
    assert kinds == {"large_disparity", "thin", "textureless", "reflective", "low_light"}
    assert hard["disparity"].dtype == np.float32 and np.isfinite(hard["disparity"]).all()


def test_hard_case_large_disparity_and_thin():
    s = _hard_scenes("large_disparity", 1)[0]
    assert default_max_disparity(192) < s["meta"]["max_disparity"] <= 0.6 * 192
    assert s["disparity"].max() <= s["meta"]["max_disparity"] + 1e-3
    for s in _hard_scenes("thin"):  # exact ground truth still: the warp proof holds on visible pixels
        assert _warp_mae(s, s["nonocc"]) < 6.0


def test_hard_case_low_light_is_dark_and_noisy():
    s = _hard_scenes("low_light", 1)[0]
    assert s["left"].mean() < 0.4 * 255 * 0.75 and s["right"].mean() < 0.4 * 255 * 0.75
    diff = s["left"].astype(np.float64)[:, 1:] - s["left"].astype(np.float64)[:, :-1]
    assert np.median(np.abs(diff)) >= 1.0  # noise: neighbouring pixels rarely equal


def test_hard_case_textureless_surfaces_are_flat():
    scenes = [s for s in _hard_scenes("textureless", 8) if s["meta"]["hard_cases"] == ["textureless"]]
    assert scenes
    for s in scenes:  # the same seed without hard cases: same geometry and lighting, textured surfaces
        plain = render_pair(s["meta"]["seed"], 96, 192)
        grad_hard = np.abs(np.diff(s["left"].astype(np.float64), axis=1)).sum(axis=2)
        grad_plain = np.abs(np.diff(plain["left"].astype(np.float64), axis=1)).sum(axis=2)
        changed = (s["left"] != plain["left"]).any(axis=2)[:, 1:]
        assert changed.mean() > 0.005
        flat_hard, flat_plain = (grad_hard[changed] <= 1).mean(), (grad_plain[changed] <= 1).mean()
        assert flat_hard > 0.7 and flat_hard > flat_plain


def test_hard_case_reflection_breaks_photo_consistency():
    scenes = [s for s in _hard_scenes("reflective", 4) if "low_light" not in s["meta"]["hard_cases"]]
    assert scenes
    for s in scenes:
        plain = render_pair(s["meta"]["seed"], 96, 192)
        assert _warp_mae(s, s["nonocc"]) > _warp_mae(plain, plain["nonocc"]) + 0.5
