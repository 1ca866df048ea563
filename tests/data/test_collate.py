"""Batching samples into tensors, and loading through a torch DataLoader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from las2.data.collate import collate_stereo
from las2.errors import InputError


def _sample(h=8, w=12, gt=True, seed=0):
    rng = np.random.default_rng(seed)
    s = {
        "left": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        "right": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        "disparity": rng.uniform(0, 5, (h, w)).astype(np.float32) if gt else None,
        "valid": rng.random((h, w)) > 0.3 if gt else None,
        "nonocc": rng.random((h, w)) > 0.5 if gt else None,
        "meta": {"name": f"s{seed}"},
    }
    return s


def test_collate_contract():
    samples = [_sample(seed=i) for i in range(3)]
    b = collate_stereo(samples)
    assert b["left"].dtype == torch.float32 and b["left"].shape == (3, 3, 8, 12) and b["left"].is_contiguous()
    assert b["disparity"].shape == (3, 1, 8, 12) and b["valid"].dtype == torch.bool
    assert b["nonocc"].shape == (3, 1, 8, 12)
    np.testing.assert_array_equal(b["left"][1].permute(1, 2, 0).numpy(), samples[1]["left"])
    s = samples[2]
    np.testing.assert_array_equal(b["disparity"][2, 0].numpy(), np.where(s["valid"], s["disparity"], 0))
    assert [m["name"] for m in b["meta"]] == ["s0", "s1", "s2"]


def test_collate_without_and_mixed_ground_truth():
    b = collate_stereo([_sample(gt=False), _sample(gt=False, seed=1)])
    assert b["disparity"] is None and b["valid"] is None and b["nonocc"] is None
    b = collate_stereo([_sample(), _sample(gt=False, seed=1)])
    assert b["valid"][1].sum() == 0 and b["valid"][0].sum() > 0 and b["nonocc"] is None


def test_collate_size_mismatch():
    with pytest.raises(InputError, match="different sizes"):
        collate_stereo([_sample(8, 12), _sample(8, 16)])
