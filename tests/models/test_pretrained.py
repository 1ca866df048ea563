"""The weights that ship inside the package: registered, small, fp16, loadable, used by default, and accurate
enough to be worth shipping (checked on pairs that are not in their training data)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

import las2
from las2.models.pretrained import ASSETS, SHIPPED, default_model, default_weights

pytestmark = pytest.mark.skipif(not SHIPPED, reason="no weights ship with this build")


def test_shipped_files_exist_are_small_and_fp16():
    from safetensors import safe_open

    for model_name, file_name in SHIPPED.items():
        path = default_weights(model_name)
        assert path is not None and path == ASSETS / file_name
        assert path.stat().st_size < 25e6
        with safe_open(str(path), "pt") as f:
            meta = f.metadata()
            float_dtypes = {f.get_tensor(k).dtype for k in f.keys() if f.get_tensor(k).is_floating_point()}
        assert meta["model"] == model_name and float_dtypes == {torch.float16}
        model = las2.create_model(model_name, weights=path)  # strict load
        assert all(torch.isfinite(p).all() for p in model.state_dict().values() if p.is_floating_point())


def test_default_model_and_weights_are_used_without_a_warning():
    name = default_model()
    assert name in SHIPPED
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        matcher = las2.StereoMatcher(name, device="cpu")
    assert matcher.weights_description.startswith("shipped default weights")


def _skimage_scores() -> tuple[float, float]:
    from skimage.data import stereo_motorcycle

    from las2.eval.metrics import bad, epe

    left, right, gt = stereo_motorcycle()
    result = las2.StereoMatcher(default_model(), device="cpu").predict(left, right)
    valid = np.isfinite(gt) & (gt > 0)
    return epe(result.disparity, gt, valid), bad(result.disparity, gt, valid, 2.0)


def test_shipped_model_is_accurate_on_the_embedded_pair():
    """scikit-image's Motorcycle (not a training pair). Random weights give EPE > 20 px; the shipped ones must
    stay within a regression margin of what they measured when they were released (EPE 1.76 px, bad-2 12.5 %,
    model card)."""
    end_point_error, bad2 = _skimage_scores()
    assert end_point_error < 1.87 and bad2 < 13.8, (end_point_error, bad2)


def test_shipped_model_on_real_pairs(shared_dir):
    """las2 eval --dataset real-mix with the shipped weights: within a regression margin of the released numbers
    (mean bad-2 8.15 %, EPE 1.18 px; SGBM given the ground-truth range: 5.10 %, 0.86 px, which the shipped
    model does not beat yet, see the model card)."""
    from las2.eval.benchmark_sets import load_benchmark
    from las2.eval.protocol import get_protocol
    from las2.eval.runner import evaluate

    dataset = load_benchmark("real-mix", shared_dir / "data")
    ours = evaluate(
        las2.StereoMatcher(default_model(), device="cpu"), dataset, get_protocol("real-mix"), progress=False
    )
    assert ours.counts["evaluated"] == 4
    assert ours.metrics["bad2.0"] < 9.2 and ours.metrics["epe"] < 1.26, ours.metrics
