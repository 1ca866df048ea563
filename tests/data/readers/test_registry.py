"""The dataset registry: every name, and every reader on a fake of its layout written by its own module."""

from __future__ import annotations

import numpy as np
import pytest

from las2.data.readers import build_dataset, dataset_layout, fake_dataset_names, list_datasets, write_fake_dataset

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


def test_records_serve_every_set_and_the_tables(tmp_path):
    from las2.data.readers import (
        DATASET_RECORDS,
        DATASETS,
        DISPARITY_ENCODINGS,
        FAKE_CAMERAS,
        FAKE_WRITERS,
        dataset_record,
    )

    readers = list_datasets()
    assert set(readers) == set(DATASETS) and set(FAKE_WRITERS) == set(readers)
    assert list_datasets(kind="generated") == ["synthetic"]
    assert set(list_datasets(kind="derived")) == {"pseudo", "real-mix"}
    assert set(list_datasets(kind=None)) == set(DATASET_RECORDS)
    assert {"kitti", "pfm", "npy", "vkitti2"} <= set(DISPARITY_ENCODINGS)
    assert FAKE_CAMERAS["vkitti2"] == dataset_record("vkitti2").fake_camera
    assert dataset_record("Middlebury_Q").defaults == {"resolution": "Q"}
    synthetic = build_dataset("synthetic", None, num_samples=3, height=32, width=64, seed=1)
    assert len(synthetic) == 3 and synthetic[0]["left"].shape == (32, 64, 3)
    with pytest.raises(Exception, match="needs a 'root' folder"):
        build_dataset("kitti2015", None)
    with pytest.raises(Exception, match="needs 'root'"):
        build_dataset("pseudo", tmp_path)
