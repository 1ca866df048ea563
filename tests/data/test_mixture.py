"""Weighted mixtures, including the stage-1 mixture builder."""

from __future__ import annotations

import numpy as np
import pytest

from las2.data.fabricate import write_fake_dataset
from las2.data.mixture import STAGE1_DATASETS, StereoMixture, build_stage1_mixture
from las2.errors import DatasetError


class _Const:
    def __init__(self, tag: int, n: int) -> None:
        self.tag, self.n, self.name = tag, n, f"d{tag}"

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        assert 0 <= i < self.n
        return {"left": np.full((2, 2, 3), self.tag, np.uint8), "meta": {"i": i}}


def _shares(mix: StereoMixture, n: int = 3000) -> np.ndarray:
    ks = np.array([mix.locate(i)[0] for i in range(n)])
    return np.bincount(ks, minlength=len(mix.datasets)) / n


def test_explicit_weights_are_respected():
    mix = StereoMixture([_Const(0, 10), _Const(1, 1000), _Const(2, 5)], weights=[0.6, 0.1, 0.3], length=3000)
    np.testing.assert_allclose(_shares(mix), [0.6, 0.1, 0.3], atol=0.03)
    item = mix[5]
    assert item["meta"]["source"] in ("d0", "d1", "d2")
    assert int(item["left"][0, 0, 0]) == mix.locate(5)[0]


def test_default_weights_follow_sizes():
    mix = StereoMixture([_Const(0, 100), _Const(1, 300)])
    assert len(mix) == 400
    np.testing.assert_allclose(mix.weights, [0.25, 0.75])
    np.testing.assert_allclose(_shares(mix), [0.25, 0.75], atol=0.03)


def test_reproducible_and_epoch_dependent():
    mix = StereoMixture([_Const(0, 50), _Const(1, 50)], seed=4)
    a = [mix.locate(i) for i in range(50)]
    assert a == [StereoMixture([_Const(0, 50), _Const(1, 50)], seed=4).locate(i) for i in range(50)]
    mix.set_epoch(1)
    assert a != [mix.locate(i) for i in range(50)]


def test_zero_weight_and_errors():
    mix = StereoMixture([_Const(0, 5), _Const(1, 5)], weights=[0, 1], length=200)
    assert set(mix.locate(i)[0] for i in range(200)) == {1}
    with pytest.raises(ValueError):
        StereoMixture([_Const(0, 5)], weights=[-1])
    with pytest.raises(ValueError):
        StereoMixture([])


def test_stage1_mixture_over_available_datasets(tmp_path):
    assert len(STAGE1_DATASETS) == 7
    write_fake_dataset("sceneflow", tmp_path / "sf", 2, 32, 64)
    write_fake_dataset("crestereo", tmp_path / "cre", 3, 32, 64)
    mix = build_stage1_mixture({"sceneflow": tmp_path / "sf", "crestereo": tmp_path / "cre"}, length=20)
    assert mix.names == ["sceneflow", "crestereo"] and len(mix) == 20
    np.testing.assert_allclose(mix.weights, [0.4, 0.6])
    sources = {mix[i]["meta"]["source"] for i in range(20)}
    assert sources == {"sceneflow", "crestereo"}
    mix = build_stage1_mixture({"sceneflow": tmp_path / "sf", "crestereo": tmp_path / "cre"},
                               weights={"sceneflow": 1.0, "crestereo": 3.0})  # fmt: skip
    np.testing.assert_allclose(mix.weights, [0.25, 0.75])
    with pytest.raises(DatasetError, match="not stage-1"):
        build_stage1_mixture({"kitti2015": tmp_path})
