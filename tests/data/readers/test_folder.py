"""The folder-of-pairs reader: its three layouts, and real pairs in ``../shared/data`` (skipped when absent)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from las2.data import formats
from las2.data.readers import build_dataset, write_disparity


def test_folder_layouts(tmp_path):
    rng = np.random.default_rng(0)
    img = lambda: rng.integers(0, 256, (16, 24, 3), dtype=np.uint8)  # noqa: E731
    # parallel left/ right/ disparity/ folders, GT as KITTI-style PNG
    for name in ("a", "b"):
        formats.write_image(tmp_path / "par" / "left" / f"{name}.png", img())
        formats.write_image(tmp_path / "par" / "right" / f"{name}.png", img())
    write_disparity(tmp_path / "par" / "disparity" / "a.png", np.full((16, 24), 3.5, np.float32), "kitti")
    ds = build_dataset("folder", tmp_path / "par")
    assert [r.name for r in ds.records] == ["a", "b"]
    assert ds[0]["disparity"][0, 0] == 3.5 and ds[1]["disparity"] is None
    # suffixed files, GT as .npy
    formats.write_image(tmp_path / "flat" / "x_left.jpg", img())
    formats.write_image(tmp_path / "flat" / "x_right.jpg", img())
    formats.write_image(tmp_path / "flat" / "y_L.png", img())
    formats.write_image(tmp_path / "flat" / "y_R.png", img())
    np.save(tmp_path / "flat" / "y_disp.npy", np.full((16, 24), 2.0, np.float32))
    ds = build_dataset("folder", tmp_path / "flat")
    assert sorted(r.name for r in ds.records) == ["x", "y"]
    y = ds[[r.name for r in ds.records].index("y")]
    assert y["disparity"].mean() == 2.0 and y["valid"].all()


def test_real_unlabeled_folder(shared_dir, disp_scale_check):
    """Every pair folder under unlabeled/ becomes one record, however many the folder holds."""
    root = shared_dir / "data" / "unlabeled"
    pair_dirs = sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "im0.png").exists())
    ds = build_dataset("folder", root)
    names = [r.name for r in ds.records]
    assert len(pair_dirs) >= 39  # the shared folder only grows
    assert sorted(names) == pair_dirs and len(set(names)) == len(names)
    assert "crestereo_demo" in names
    x = ds[names.index("eth3d_delivery_area_1l")]
    assert x["disparity"] is None and x["valid"] is None and x["left"].shape[2] == 3
    # single-channel grey pairs are read as three identical channels
    grey = [n for n in pair_dirs if Image.open(root / n / "im0.png").mode in ("L", "I;16")]
    if grey:
        g = ds[names.index(grey[0])]["left"]
        assert g.shape[2] == 3 and np.array_equal(g[..., 0], g[..., 1]) and np.array_equal(g[..., 1], g[..., 2])


def test_real_middlebury_as_folder_pairs(shared_dir, disp_scale_check):
    """The generic folder dataset also reads Middlebury-style pairs with GT, masks and calibration."""
    x = build_dataset("folder", shared_dir / "data" / "MiddEval3" / "trainingQ")[0]
    assert x["meta"]["name"] == "Motorcycle" and int(x["nonocc"].sum()) == 319_078
    assert x["meta"]["calib"]["ndisp"] == 70
