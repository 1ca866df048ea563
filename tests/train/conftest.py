"""Fixtures for the training tests: synthetic pair folders and a shared short stage-1 run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from train_helpers import CONFIGS, TINY


@pytest.fixture(scope="session")
def pair_folder(tmp_path_factory) -> tuple[Path, Path]:
    """Six synthetic 64×128 pairs as a ``folder`` dataset (``<name>/im0.png, im1.png``), plus a teacher folder
    with their exact left/right disparities (``<name>/disp0.pfm, disp1.pfm``), as another program would write."""
    from las2.data import formats
    from las2.data.synthetic import render_pair

    root = tmp_path_factory.mktemp("pairs")
    pairs, teacher = root / "pairs", root / "teacher"
    for i in range(6):
        s = render_pair(100 + i, 64, 128, return_right_disparity=True)
        name = f"pair{i:02d}"
        formats.write_image(pairs / name / "im0.png", s["left"])
        formats.write_image(pairs / name / "im1.png", s["right"])
        formats.write_pfm(teacher / name / "disp0.pfm", s["disparity"].astype(np.float32))
        formats.write_pfm(teacher / name / "disp1.pfm", s["disparity_right"].astype(np.float32))
    return pairs, teacher


@pytest.fixture(scope="session")
def stage1_run(tmp_path_factory) -> Path:
    """A 40-step stage-1 run of TinyStereoNet (its last.safetensors initialises the stage-2/3 tests)."""
    from las2.train.config import load_config
    from las2.train.trainer import Trainer

    out = tmp_path_factory.mktemp("stage1")
    cfg = load_config(
        CONFIGS / "cpu-tiny-stage1.yaml", [*TINY, "steps=40", "data.train.0.num_samples=32", "checkpoint.every=0"]
    )
    result = _quiet_run(Trainer(cfg, out))
    assert result.step == 40 and (out / "last.safetensors").is_file()
    return out


def _quiet_run(trainer):
    import torch

    threads = torch.get_num_threads()
    try:
        return trainer.run()
    finally:
        torch.set_num_threads(threads)


@pytest.fixture
def quiet_run():
    return _quiet_run
