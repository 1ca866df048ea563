"""SceneFlow reader: options on a fake layout, the real sample in ``../shared/data`` (skipped when absent)."""

from __future__ import annotations

import pytest

from las2.data.readers import build_dataset, write_fake_dataset
from las2.errors import DatasetError


def test_sceneflow_options(tmp_path):
    write_fake_dataset("sceneflow", tmp_path, 2, 32, 64)
    assert len(build_dataset("sceneflow", tmp_path, passes=("clean", "final"))) == 4
    assert len(build_dataset("sceneflow", tmp_path / "FlyingThings3D", passes="final")) == 2  # merged-tree root
    with pytest.raises(DatasetError, match="Expected layout"):
        build_dataset("sceneflow", tmp_path, split="test")  # the fakes are all TRAIN
    with pytest.raises(ValueError):
        build_dataset("sceneflow", tmp_path, subsets=("nope",))


def test_real_sceneflow(shared_dir, disp_scale_check):
    x = build_dataset("sceneflow", shared_dir / "data" / "SceneFlow")[0]
    assert x["left"].shape == (540, 960, 3)  # RGBA on disk, alpha dropped
    assert x["valid"].all()
    assert x["disparity"].min() == pytest.approx(1.206, abs=0.01)
    assert x["disparity"].max() == pytest.approx(130.36, abs=0.01)
    e = disp_scale_check(x, x["valid"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]
