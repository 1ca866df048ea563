"""Fixtures for the deployment tests: small seeded models with non-trivial BatchNorm statistics."""

from __future__ import annotations

import pytest
import torch
from torch import nn


def randomize_batchnorm(model: nn.Module, seed: int = 0) -> nn.Module:
    """Give every BatchNorm random running statistics and affine parameters (so folding is really tested)."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                n = m.num_features
                m.running_mean.copy_(torch.randn(n, generator=generator) * 0.2)
                m.running_var.copy_(torch.rand(n, generator=generator) + 0.5)
                m.weight.copy_(torch.rand(n, generator=generator) + 0.5)
                m.bias.copy_(torch.randn(n, generator=generator) * 0.1)
    return model


@pytest.fixture(scope="session")
def randomize_bn():
    """The :func:`randomize_batchnorm` helper, as a fixture (test modules cannot import conftest)."""
    return randomize_batchnorm


@pytest.fixture(scope="session")
def model_s() -> nn.Module:
    """LAS2-S with seeded random weights and randomized BatchNorm, eval mode."""
    import las2

    torch.manual_seed(0)
    return randomize_batchnorm(las2.create_model("las2-s")).eval()


@pytest.fixture(scope="session")
def reference_s(shared_dir):
    """(LAS2-S with the reference random weights, vectors dict) from ``shared/reference/las2``."""
    from safetensors.torch import load_file

    import las2

    ref = shared_dir / "reference" / "las2"
    weights, vectors = ref / "las2_s_random.safetensors", ref / "vectors_s.safetensors"
    if not weights.is_file() or not vectors.is_file():
        pytest.skip(f"LAS2-S reference vectors not found in {ref}")
    return las2.create_model("las2-s", weights=weights), load_file(str(vectors))


@pytest.fixture(scope="session")
def reference_h(shared_dir):
    """(LAS2-H with the reference random weights, vectors dict), skipped if H or the files are missing."""
    from safetensors.torch import load_file

    import las2

    if "las2-h" not in las2.list_models():
        pytest.skip("las2-h is not registered")
    ref = shared_dir / "reference" / "las2"
    weights, vectors = ref / "las2_h_random.safetensors", ref / "vectors_h.safetensors"
    if not weights.is_file() or not vectors.is_file():
        pytest.skip(f"LAS2-H reference vectors not found in {ref}")
    return las2.create_model("las2-h", weights=weights), load_file(str(vectors))
