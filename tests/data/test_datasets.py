"""Dataset readers: every layout on fixtures written by the project's own writers, the real samples in
``../shared/data`` (skipped when absent), and bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from PIL import Image

from las2.data import formats
from las2.data.datasets import build_dataset, dataset_layout, list_datasets
from las2.data.fabricate import fake_dataset_names, write_fake_dataset
from las2.errors import DatasetError

# datasets read without ground truth, and the (absolute, relative) decoding tolerance of the others
_NO_GT = {"flickr1024", "holopix50k", "southkensv", "uasol"}
_TOL = {
    "sceneflow": (0, 0), "folder": (0, 0), "eth3d": (0, 0), "middlebury": (0, 0), "middlebury-f": (0, 0),
    "middlebury-h": (0, 0), "middlebury-q": (0, 0), "tartanair": (1e-4, 1e-5), "kitti2012": (0.002, 0),
    "kitti2015": (0.002, 0), "drivingstereo": (0.002, 0), "drivingstereo-weather": (0.004, 0),
    "instereo2k": (0.005, 0), "crestereo": (0.016, 0), "fsd": (0.0006, 0), "fallingthings": (0, 2e-3),
    "vkitti2": (0, 3e-3), "dynamic-replica": (0, 1.5e-3),
}  # fmt: skip
_JPEG = {"fallingthings", "fsd", "crestereo", "vkitti2", "holopix50k", "drivingstereo"}


def test_registry_names():
    names = list_datasets()
    for n in ("sceneflow", "fallingthings", "fsd", "crestereo", "vkitti2", "tartanair", "dynamic-replica",
              "flickr1024", "instereo2k", "holopix50k", "drivingstereo", "southkensv", "uasol", "kitti2012",
              "kitti2015", "eth3d", "middlebury-f", "middlebury-h", "middlebury-q", "drivingstereo-weather",
              "folder"):  # fmt: skip
        assert n in names
    assert set(fake_dataset_names()) == set(names)
    assert "disp0GT.pfm" in dataset_layout("eth3d")


@pytest.mark.parametrize("name", fake_dataset_names())
def test_reader_on_fabricated_layout(tmp_path, name):
    samples = write_fake_dataset(name, tmp_path / name, num_samples=2, height=40, width=80, seed=5)
    ds = build_dataset(name, tmp_path / name)
    assert len(ds) == 2
    names = set()
    for i, ref in enumerate(samples):
        x = ds[i]
        assert x["left"].dtype == np.uint8 and x["left"].shape == (40, 80, 3) and x["right"].shape == (40, 80, 3)
        img_err = np.abs(x["left"].astype(int) - ref["left"]).mean()
        assert img_err < (12 if name in _JPEG else 1e-9), img_err
        meta = x["meta"]
        assert meta["dataset"].startswith(name.split("-")[0]) and meta["index"] == i
        names.add(meta["name"])
        if name in _NO_GT:
            assert x["disparity"] is None and x["valid"] is None
            continue
        d, v = x["disparity"], x["valid"]
        assert d.dtype == np.float32 and v.dtype == bool and d.shape == (40, 80)
        assert v.mean() > 0.8, v.mean()  # most of the GT survived the encoding
        assert (d[~v] == 0).all()
        atol, rtol = _TOL[name]
        np.testing.assert_allclose(d[v], ref["disparity"][v], atol=atol + 1e-5, rtol=rtol)
        if x["nonocc"] is not None:
            assert x["nonocc"].dtype == bool
            np.testing.assert_array_equal(x["nonocc"], ref["nonocc"] & v)
    assert len(names) == 2


def test_calibration_in_meta(tmp_path):
    write_fake_dataset("middlebury-q", tmp_path, 1, 32, 64)
    calib = build_dataset("middlebury-q", tmp_path)[0]["meta"]["calib"]
    assert calib["cam0"].shape == (3, 3) and calib["width"] == 64 and "ndisp" in calib
    write_fake_dataset("kitti2015", tmp_path / "k", 1, 32, 64)
    kc = build_dataset("kitti2015", tmp_path / "k")[0]["meta"]["calib"]
    assert kc["P_rect_02"].shape == (3, 4)
    write_fake_dataset("vkitti2", tmp_path / "v", 1, 32, 64)
    vc = build_dataset("vkitti2", tmp_path / "v")[0]["meta"]["calib"]
    assert vc["baseline_m"] == pytest.approx(0.5) and vc["fx"] == pytest.approx(100.0)


def test_sceneflow_options(tmp_path):
    write_fake_dataset("sceneflow", tmp_path, 2, 32, 64)
    assert len(build_dataset("sceneflow", tmp_path, passes=("clean", "final"))) == 4
    assert len(build_dataset("sceneflow", tmp_path / "FlyingThings3D", passes="final")) == 2  # merged-tree root
    with pytest.raises(DatasetError, match="Expected layout"):
        build_dataset("sceneflow", tmp_path, split="test")  # the fakes are all TRAIN
    with pytest.raises(ValueError):
        build_dataset("sceneflow", tmp_path, subsets=("nope",))


def test_max_disparity_and_index_cache(tmp_path):
    write_fake_dataset("sceneflow", tmp_path / "sf", 2, 32, 64)
    cache = tmp_path / "cache"
    ds = build_dataset("sceneflow", tmp_path / "sf", max_disparity=5.0, cache_dir=cache)
    x = ds[0]
    assert not x["valid"][x["disparity"] >= 5].any() and (x["disparity"] < 5).all()
    assert ds.index.from_cache is False
    assert build_dataset("sceneflow", tmp_path / "sf", cache_dir=cache).index.from_cache


def test_transform_is_seeded_per_sample(tmp_path):
    from las2.data.augmentation import StereoAugmentation

    write_fake_dataset("folder", tmp_path, 2, 40, 80)
    ds = build_dataset("folder", tmp_path, transform=StereoAugmentation((16, 32)), seed=1)
    assert ds[1]["meta"]["crop"] == ds[1]["meta"]["crop"]
    assert ds[1]["left"].shape == (16, 32, 3)
    crops = set()
    for e in range(5):
        ds.set_epoch(e)
        crops.add(ds[1]["meta"]["crop"])
    assert len(crops) > 1


# -------------------------------------------------------------------------------------------- bad input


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


# ------------------------------------------------------------------------------------------ real samples


def _disp_scale_check(x: dict, mask: np.ndarray) -> dict[float, float]:
    """Mean grey difference left vs right sampled at x - k·d for several k (the true scale k = 1 is best)."""
    lg = x["left"].astype(np.float64).mean(axis=2)
    rg = x["right"].astype(np.float64).mean(axis=2)
    h, w = lg.shape
    out = {}
    for k in (0.5, 1.0, 2.0):
        xr = np.arange(w)[None, :] - k * x["disparity"]
        ok = mask & (xr >= 0) & (xr <= w - 1)
        x0 = np.clip(np.floor(xr).astype(int), 0, w - 2)
        f = xr - x0
        rows = np.arange(h)[:, None]
        warped = rg[rows, x0] * (1 - f) + rg[rows, x0 + 1] * f
        out[k] = float(np.abs(warped - lg)[ok].mean())
    return out


def test_real_kitti2015(shared_dir):
    x = build_dataset("kitti2015", shared_dir / "data" / "KITTI2015")[0]
    assert x["left"].shape == (375, 1242, 3) and x["meta"]["name"] == "000046_10"
    v = x["valid"]
    assert v.mean() == pytest.approx(0.118, abs=0.002)
    assert x["disparity"][v].min() == pytest.approx(4.87, abs=0.01)
    assert x["disparity"][v].max() == pytest.approx(65.74, abs=0.01)
    e = _disp_scale_check(x, v)
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]


def test_real_eth3d(shared_dir):
    x = build_dataset("eth3d", shared_dir / "data" / "ETH3D")[0]
    assert x["left"].shape == (490, 941, 3) and x["meta"]["name"] == "playground_1l"
    assert x["valid"].mean() == pytest.approx(0.496, abs=0.002)
    assert x["nonocc"] is None  # this sample ships without mask0nocc.png
    assert x["meta"]["calib"]["baseline"] == pytest.approx(59.5549) and x["meta"]["calib"]["doffs"] == 0
    e = _disp_scale_check(x, x["valid"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]


def test_real_middlebury(shared_dir):
    for root in (shared_dir / "data" / "MiddEval3", shared_dir / "data"):
        ds = build_dataset("middlebury-q", root)
        assert len(ds) == 1
    x = ds[0]
    assert x["left"].shape == (497, 741, 3) and x["meta"]["name"] == "Motorcycle"
    assert int(x["nonocc"].sum()) == 319_078 and int((~x["valid"]).sum()) == 7_684
    assert x["meta"]["calib"]["doffs"] == pytest.approx(32.778) and x["meta"]["calib"]["ndisp"] == 70
    e = _disp_scale_check(x, x["nonocc"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]
    with pytest.raises(DatasetError, match="Expected layout"):
        build_dataset("middlebury-h", shared_dir / "data" / "MiddEval3")


def test_real_sceneflow(shared_dir):
    x = build_dataset("sceneflow", shared_dir / "data" / "SceneFlow")[0]
    assert x["left"].shape == (540, 960, 3)  # RGBA on disk, alpha dropped
    assert x["valid"].all()
    assert x["disparity"].min() == pytest.approx(1.206, abs=0.01)
    assert x["disparity"].max() == pytest.approx(130.36, abs=0.01)
    e = _disp_scale_check(x, x["valid"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]


def test_real_unlabeled_folder(shared_dir):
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


def test_real_middlebury_as_folder_pairs(shared_dir):
    """The generic folder dataset also reads Middlebury-style pairs with GT, masks and calibration."""
    x = build_dataset("folder", shared_dir / "data" / "MiddEval3" / "trainingQ")[0]
    assert x["meta"]["name"] == "Motorcycle" and int(x["nonocc"].sum()) == 319_078
    assert x["meta"]["calib"]["ndisp"] == 70


def test_folder_layouts(tmp_path):
    rng = np.random.default_rng(0)
    img = lambda: rng.integers(0, 256, (16, 24, 3), dtype=np.uint8)  # noqa: E731
    # parallel left/ right/ disparity/ folders, GT as KITTI-style PNG
    for name in ("a", "b"):
        formats.write_image(tmp_path / "par" / "left" / f"{name}.png", img())
        formats.write_image(tmp_path / "par" / "right" / f"{name}.png", img())
    formats.write_disparity(tmp_path / "par" / "disparity" / "a.png", np.full((16, 24), 3.5, np.float32), "kitti")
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


def test_kitti2012_grayscale_fallback_and_tartanair_nan(tmp_path):
    write_fake_dataset("kitti2012", tmp_path / "k", 1, 32, 64)
    t = tmp_path / "k" / "training"
    (t / "colored_0").rename(t / "image_0")
    (t / "colored_1").rename(t / "image_1")
    assert build_dataset("kitti2012", tmp_path / "k")[0]["left"].shape == (32, 64, 3)
    write_fake_dataset("tartanair", tmp_path / "t", 1, 32, 64)
    npy = next((tmp_path / "t").rglob("*_left_depth.npy"))
    depth = np.load(npy)
    depth[1, 1] = np.nan
    np.save(npy, depth)
    with pytest.raises(DatasetError, match="NaN.*_left_depth.npy"):
        build_dataset("tartanair", tmp_path / "t")[0]
