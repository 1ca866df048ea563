"""bf16 autocast on the CPU (the CI stand-in for the GPU mixed-precision path) and run-time helpers.

Tolerance (documented in docs/deployment.md): on the LAS2-S reference pair with the reference random weights,
bf16 autocast differs from fp32 by ≈0.07 px on average and ≈1 px at worst; the test allows mean ≤ 0.5 px and
max ≤ 8 px (disparities there average 89 px), and requires finite float32 outputs and confidence in [0, 1].
"""

from __future__ import annotations

import pytest
import torch

from las2.deploy.runtime import autocast, set_threads
from las2.errors import InputError


def test_bf16_autocast_on_cpu_close_to_fp32(reference_s):
    model, vectors = reference_s
    left = vectors["left"][..., :128, :256].float()
    right = vectors["right"][..., :128, :256].float()
    with torch.inference_mode():
        ref = model(left, right, test_mode=True)
        with autocast("cpu", "bf16"):
            disp, conf = model.infer(left, right)
    disp, conf = disp.float(), conf.float()
    assert torch.isfinite(disp).all() and torch.isfinite(conf).all()
    diff = (disp - ref).abs()
    assert diff.mean().item() <= 0.5
    assert diff.max().item() <= 8.0
    assert 0.0 <= conf.min().item() and conf.max().item() <= 1.0


def test_autocast_rejects_fp16_on_cpu_and_unknown_dtypes():
    with pytest.raises(InputError, match="bf16"):
        autocast("cpu", "fp16")
    with pytest.raises(InputError, match="amp"):
        autocast("cuda", "int8")
    with autocast("cpu", None):
        assert not torch.is_autocast_enabled("cpu")


def test_set_threads_round_trip():
    current = torch.get_num_threads()
    try:
        assert set_threads(1) == 1
        assert set_threads(None) == 1
    finally:
        torch.set_num_threads(current)
    with pytest.raises(InputError):
        set_threads(0)
