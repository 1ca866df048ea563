"""KITTI 2012/2015 readers: the grayscale fallback, the real KITTI 2015 sample (skipped when absent)."""

from __future__ import annotations

import pytest

from las2.data.readers import build_dataset, write_fake_dataset


def test_kitti2012_grayscale_fallback(tmp_path):
    write_fake_dataset("kitti2012", tmp_path / "k", 1, 32, 64)
    t = tmp_path / "k" / "training"
    (t / "colored_0").rename(t / "image_0")
    (t / "colored_1").rename(t / "image_1")
    assert build_dataset("kitti2012", tmp_path / "k")[0]["left"].shape == (32, 64, 3)


def test_real_kitti2015(shared_dir, disp_scale_check):
    x = build_dataset("kitti2015", shared_dir / "data" / "KITTI2015")[0]
    assert x["left"].shape == (375, 1242, 3) and x["meta"]["name"] == "000046_10"
    v = x["valid"]
    assert v.mean() == pytest.approx(0.118, abs=0.002)
    assert x["disparity"][v].min() == pytest.approx(4.87, abs=0.01)
    assert x["disparity"][v].max() == pytest.approx(65.74, abs=0.01)
    e = disp_scale_check(x, v)
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]
