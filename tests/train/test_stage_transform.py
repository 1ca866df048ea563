"""The per-sample stage transform: rescaling and vertical-flip options, crop size, option validation."""

from __future__ import annotations

import numpy as np
import pytest

from las2.errors import InputError
from las2.train.config import config_from_dict
from las2.train.dataset_specs import StageTransform


def _cfg(augment: dict, stage: int = 3):
    return config_from_dict(
        {
            "stage": stage,
            "data": {"crop": [32, 64], "augment": augment, "train": [{"name": "synthetic", "num_samples": 1}]},
        }
    )


def _sample(h: int = 40, w: int = 80) -> dict:
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.dstack([xx % 256, yy % 256, (xx + yy) % 256]).astype(np.uint8)
    return {"left": img, "right": img.copy(), "disparity": (5 + 0.1 * xx).astype(np.float32),
            "valid": np.ones((h, w), bool), "nonocc": None, "meta": {}}  # fmt: skip


def test_scale_and_vflip_options_apply():
    transform = StageTransform(_cfg({"scale": [0.5, 2.0], "stretch": 0.2, "vflip": 0.5}))
    factors, flips = [], []
    for seed in range(12):
        out = transform(_sample(), np.random.default_rng(seed))
        assert out["left"].shape == (32, 64, 3) and out["disparity"].shape == (32, 64)
        assert out["meta"]["pad"] == (0, 0)  # rescaling never shrinks below the crop
        factors.append(out["meta"]["scale"][1])
        flips.append(out["meta"]["vflip"])
        # disparity scaled with the image: 5 + 0.1·x at scale sx becomes (5 + 0.1·x/sx)·sx
        assert out["disparity"].min() >= 5 * out["meta"]["scale"][1] - 1e-4
    assert max(factors) > 1.2 and min(factors) < 1.0 and any(flips) and not all(flips)


def test_without_options_only_crops():
    out = StageTransform(_cfg({}))(_sample(), np.random.default_rng(0))
    assert "scale" not in out["meta"] and "vflip" not in out["meta"] and out["left"].shape == (32, 64, 3)


@pytest.mark.parametrize(
    "augment, match",
    [({"zoom": 1}, "unknown"), ({"scale": 2.0}, r"\[min, max\]"), ({"scale": [2, 1]}, "min <= max"),
     ({"vflip": 1.5}, "probability")],
)  # fmt: skip
def test_bad_options_are_errors(augment, match):
    with pytest.raises(InputError, match=match):
        StageTransform(_cfg(augment))


def test_same_generator_same_sample_and_crop_matches_ground_truth():
    transform = StageTransform(_cfg({"photometric": {}, "vflip": 0.5}, stage=2))
    s = _sample()
    a = transform(s, np.random.default_rng([0, 0, 7]))
    b = transform(s, np.random.default_rng([0, 0, 7]))
    for k in ("left", "right", "disparity", "valid", "left_student", "right_student"):
        np.testing.assert_array_equal(a[k], b[k])
    y0, x0, h, w = a["meta"]["crop"]
    gt = s["disparity"][::-1] if a["meta"]["vflip"] else s["disparity"]
    np.testing.assert_array_equal(a["disparity"], gt[y0 : y0 + h, x0 : x0 + w])
