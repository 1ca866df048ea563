"""What every reader shares (``StereoDataset``): ground-truth limits, the index cache, and bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from las2.data import formats
from las2.data.readers import build_dataset, write_fake_dataset
from las2.errors import DatasetError


def test_max_disparity_and_index_cache(tmp_path):
    write_fake_dataset("sceneflow", tmp_path / "sf", 2, 32, 64)
    cache = tmp_path / "cache"
    ds = build_dataset("sceneflow", tmp_path / "sf", max_disparity=5.0, cache_dir=cache)
    x = ds[0]
    assert not x["valid"][x["disparity"] >= 5].any() and (x["disparity"] < 5).all()
    assert ds.index.from_cache is False
    assert build_dataset("sceneflow", tmp_path / "sf", cache_dir=cache).index.from_cache


def test_missing_root_shows_layout(tmp_path):
    with pytest.raises(DatasetError, match=r"(?s)root not found.*Expected layout.*image_2"):
        build_dataset("kitti2015", tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"(?s)no samples found.*two_view_training"):
        build_dataset("eth3d", tmp_path / "empty")
    with pytest.raises(DatasetError, match="unknown dataset"):
        build_dataset("imagenet", tmp_path)


def test_corrupt_file_raises_or_skips(tmp_path):
    write_fake_dataset("kitti2015", tmp_path, 3, 32, 64)
    bad = tmp_path / "training" / "image_2" / "000001_10.png"
    bad.write_bytes(bad.read_bytes()[:60])
    ds = build_dataset("kitti2015", tmp_path)
    with pytest.raises(DatasetError, match="000001_10.png"):
        ds[1]
    skip = build_dataset("kitti2015", tmp_path, on_error="skip")
    x = skip[1]
    assert x["meta"]["name"] == "000002_10" and len(skip.failures) == 1
    assert "000001_10.png" in skip.failures[0].error
    failures = build_dataset("kitti2015", tmp_path).verify(drop=False)
    assert [f.index for f in failures] == [1]
    dropped = build_dataset("kitti2015", tmp_path)
    dropped.verify(drop=True)
    assert len(dropped) == 2


def test_nan_in_dense_ground_truth(tmp_path):
    write_fake_dataset("sceneflow", tmp_path, 2, 32, 64)
    gt = tmp_path / "FlyingThings3D" / "disparity" / "TRAIN" / "A" / "0000" / "left" / "0000.pfm"
    d = formats.read_pfm(gt)
    d[3, 4] = np.nan
    formats.write_pfm(gt, d)
    with pytest.raises(DatasetError, match=r"NaN/inf.*0000\.pfm"):
        build_dataset("sceneflow", tmp_path)[0]
    skip = build_dataset("sceneflow", tmp_path, on_error="skip")
    assert skip[0]["meta"]["name"].endswith("0001") and len(skip.failures) == 1
    # ETH3D marks missing GT with +inf: that is not an error, NaN is
    write_fake_dataset("eth3d", tmp_path / "e", 1, 32, 64)
    egt = tmp_path / "e" / "two_view_training_gt" / "scene_00" / "disp0GT.pfm"
    assert not build_dataset("eth3d", tmp_path / "e")[0]["valid"].all()
    d = formats.read_pfm(egt)
    d[0, 0] = np.nan
    formats.write_pfm(egt, d)
    with pytest.raises(DatasetError, match="NaN.*disp0GT.pfm"):
        build_dataset("eth3d", tmp_path / "e")[0]


def test_size_mismatch(tmp_path):
    write_fake_dataset("folder", tmp_path, 2, 32, 64)
    formats.write_image(tmp_path / "pair_000" / "im1.png", np.zeros((30, 64, 3), np.uint8))
    with pytest.raises(DatasetError, match=r"left/right size mismatch.*im0.png.*64x32.*im1.png.*64x30"):
        build_dataset("folder", tmp_path)[0]
    formats.write_pfm(tmp_path / "pair_001" / "disp0GT.pfm", np.ones((10, 10), np.float32))
    with pytest.raises(DatasetError, match="ground truth.*disp0GT.pfm"):
        build_dataset("folder", tmp_path)[1]


def test_incomplete_pairs_are_skipped_with_a_warning(tmp_path, caplog):
    write_fake_dataset("crestereo", tmp_path, 3, 32, 64)
    (tmp_path / "tree" / "0001_right.jpg").unlink()
    with caplog.at_level(logging.WARNING, logger="las2.data"):
        ds = build_dataset("crestereo", tmp_path)
    assert len(ds) == 2 and "incomplete" in caplog.text
