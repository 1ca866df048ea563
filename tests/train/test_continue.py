"""Continuing a campaign: `weights: shipped`, pseudo-labels written on first use, --max-minutes, channels-last."""

from __future__ import annotations

import pytest
import torch
from train_helpers import CONFIGS, TINY, losses, run_cli

from las2.errors import InputError
from las2.train.config import ModelSection, load_config
from las2.train.trainer import Trainer

pytestmark = pytest.mark.slow  # training runs that resume from weights


def test_shipped_weights_are_the_packaged_file():
    from las2.models.pretrained import default_weights
    from las2.models.weights import read_state_dict
    from las2.train.build import build_model

    path = default_weights("las2-s")
    if path is None:
        pytest.skip("no shipped LAS2-S weights in this checkout")
    model = build_model(ModelSection(name="las2-s", weights="shipped"))
    shipped = read_state_dict(path)
    key = "cost_agg.conv_start.0.weight" if "cost_agg.conv_start.0.weight" in shipped else next(iter(shipped))
    assert torch.equal(model.state_dict()[key], shipped[key].float())
    with pytest.raises(InputError, match="no weights ship"):
        build_model(ModelSection(name="las2-m", weights="shipped"))


def test_pseudo_spec_with_teacher_labels_once(pair_folder, tmp_path):
    from las2.train.dataset_specs import build_dataset_from_spec, label_if_missing

    pairs, teacher_dir = pair_folder
    labels = tmp_path / "labels"
    spec = {"name": "pseudo", "root": str(pairs), "labels": str(labels), "teacher": str(teacher_dir)}
    ds = build_dataset_from_spec(spec)
    assert len(ds) == 6 and (labels / "pseudo_labels.json").is_file()
    sample = ds[0]
    assert sample["disparity"].shape == sample["left"].shape[:2] and 0.3 < sample["valid"].mean() <= 1.0
    stamp = (labels / "pseudo_labels.json").stat().st_mtime_ns
    from las2.data import build_dataset

    assert label_if_missing(build_dataset("folder", pairs), labels, str(teacher_dir)) is False
    assert (labels / "pseudo_labels.json").stat().st_mtime_ns == stamp
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".labels.")]  # no temporary folder left


def test_max_minutes_stops_with_a_resumable_checkpoint(tmp_path, quiet_run):
    cfg = load_config(CONFIGS / "cpu-tiny-stage1.yaml", [*TINY, "steps=6", "checkpoint.every=0"])
    result = quiet_run(Trainer(cfg, tmp_path, max_minutes=1e-6))  # the first step already passes the deadline
    assert result.step == 1 and not result.interrupted and (tmp_path / "last.pt").is_file()
    result = quiet_run(Trainer(cfg, tmp_path, resume="auto"))
    assert result.step == 6 and sorted(losses(tmp_path)) == [1, 2, 3, 4, 5, 6]


def test_max_minutes_is_checked_on_the_command_line(tmp_path):
    proc = run_cli("train", str(CONFIGS / "cpu-tiny-stage1.yaml"), "--out", str(tmp_path), "--max-minutes", "-1")
    assert proc.returncode == 2 and "--max-minutes" in proc.stderr and "Traceback" not in proc.stderr


def test_channels_last_trains_the_same(tmp_path, quiet_run):
    curves = {}
    for flag in ("false", "true"):
        cfg = load_config(
            CONFIGS / "cpu-tiny-stage1.yaml", [*TINY, "steps=3", "checkpoint.every=0", f"model.channels_last={flag}"]
        )
        quiet_run(Trainer(cfg, tmp_path / flag))
        curves[flag] = losses(tmp_path / flag)
    assert sorted(curves["true"]) == [1, 2, 3]
    for step, value in curves["false"].items():
        assert curves["true"][step] == pytest.approx(value, rel=1e-4, abs=1e-5)


def test_pseudo_cache_gives_the_same_samples(pair_folder, tmp_path):
    import numpy as np

    from las2.train.dataset_specs import build_dataset_from_spec

    pairs, teacher_dir = pair_folder
    spec = {"name": "pseudo", "root": str(pairs), "labels": str(tmp_path / "labels"), "teacher": str(teacher_dir)}
    plain, cached = build_dataset_from_spec(spec), build_dataset_from_spec({**spec, "cache": True})
    first = cached[2]
    first["left"][:] = 0  # a transform writing into its input must not change the cache
    for key in ("left", "right", "disparity", "valid"):
        assert np.array_equal(cached[2][key], plain[2][key])
    assert list(cached.cache) == [2]
