"""Initialising LAS2-H from LAS2-M weights, and freezing / unfreezing the shared base."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import torch

import las2
from las2.errors import CheckpointError
from las2.models.shared_base import BASE_MODULES, freeze_base, init_from_m, unfreeze_base

HEAD_MODULES = ("spx_2_gru", "spx_gru", "cnet", "cam", "sam", "update_block")


def _randomized(state: dict[str, torch.Tensor], seed: int) -> dict[str, torch.Tensor]:
    """Every floating tensor (BN statistics too) replaced by seeded noise, so a copy is distinguishable."""
    g = torch.Generator().manual_seed(seed)
    return {
        k: (torch.randn(v.shape, generator=g).abs() + 0.1 if v.is_floating_point() else v + 7) for k, v in state.items()
    }


@pytest.fixture(scope="module")
def m_state() -> dict[str, torch.Tensor]:
    return _randomized(las2.create_model("las2-m").state_dict(), seed=0)


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and torch.equal(a, b)


def test_create_model_init_from_copies_the_shared_modules(m_state, caplog) -> None:
    with caplog.at_level(logging.INFO, logger="las2.models.shared_base"):
        model = las2.create_model("las2-h", init_from=m_state)
    state = model.state_dict()
    report = model.init_report
    for key in state:
        prefix = key.split(".", 1)[0]
        if prefix in BASE_MODULES or prefix == "stem_2":
            assert _same(state[key], m_state[key]), key
            assert key in report.copied
        else:
            assert prefix in HEAD_MODULES and key not in m_state, key
            assert key in report.left_random
    assert set(report.copied) | set(report.left_random) == set(state)
    assert not set(report.copied) & set(report.left_random)
    counts = report.by_module()
    fnet_keys = sum(k.startswith("fnet.") for k in state)
    agg_keys = sum(k.startswith("cost_agg.") for k in state)
    assert counts["fnet"] == (fnet_keys, fnet_keys) and counts["cost_agg"] == (agg_keys, agg_keys)
    assert counts["update_block"][0] == 0
    # M's feed-forward head and its stem BatchNorm have no counterpart in H
    assert set(report.unused) == set(m_state) - set(state)
    assert any(k.startswith("refine_1.") for k in report.unused)
    assert any(k.startswith("stem_2.0.block.1.") for k in report.unused)
    assert state["update_block.gru04.conv1.0.weight"].std() > 0  # the tail keeps its random initialisation
    assert "fnet" in caplog.text and "copied" in caplog.text
    assert "update_block: 0/" in report.summary()


def test_init_from_a_file_and_restricted_modules(m_state, tmp_path: Path) -> None:
    from safetensors.torch import save_file

    path = tmp_path / "las2_m.safetensors"
    save_file(m_state, str(path))
    model = las2.create_model("las2-h")
    report = init_from_m(model, path, modules=BASE_MODULES)
    assert report.source == str(path)
    state = model.state_dict()
    assert _same(state["cost_agg.conv4.14.block.mlp.3.weight"], m_state["cost_agg.conv4.14.block.mlp.3.weight"])
    assert not _same(state["stem_2.0.block.0.weight"], m_state["stem_2.0.block.0.weight"])
    assert "stem_2.0.block.0.weight" in report.left_random


@pytest.mark.parametrize("variant", ["las2-s", "las2-l", "las2-h"])
def test_init_from_rejects_other_variants(variant: str) -> None:
    state = las2.create_model(variant).state_dict()
    with pytest.raises(CheckpointError, match="expects LAS2-M"):
        las2.create_model("las2-h", init_from=state)


def test_weights_still_override_init_from(m_state) -> None:
    h_state = _randomized(las2.create_model("las2-h").state_dict(), seed=5)
    model = las2.create_model("las2-h", weights=h_state, init_from=m_state)
    assert _same(model.state_dict()["fnet.out_conv.block.0.weight"], h_state["fnet.out_conv.block.0.weight"])


def test_freeze_and_unfreeze_the_base(m_state) -> None:
    model = las2.create_model("las2-h", init_from=m_state)
    frozen = freeze_base(model)
    assert frozen and all(k.split(".", 1)[0] in BASE_MODULES for k in frozen)
    for name, parameter in model.named_parameters():
        assert parameter.requires_grad == (name.split(".", 1)[0] not in BASE_MODULES), name
    model.train()  # a trainer calls this every epoch: the frozen base must keep its BN statistics
    assert model.training and model.update_block.training
    assert not model.fnet.training and not any(m.training for m in model.cost_agg.modules())
    stats = model.fnet.backbone.patch_embed.norm.running_mean.clone()
    g = torch.Generator().manual_seed(0)
    left = torch.rand(1, 3, 32, 64, generator=g) * 255
    preds = model(left, left.roll(-2, dims=-1), iters=1)
    assert torch.equal(model.fnet.backbone.patch_embed.norm.running_mean, stats)
    preds[0].mean().backward()
    assert model.fnet.backbone.patch_embed.proj.weight.grad is None
    assert model.update_block.encoder.convc1.weight.grad is not None

    thawed = unfreeze_base(model)
    assert sorted(thawed) == sorted(frozen)
    assert all(p.requires_grad for p in model.parameters())
    assert model.fnet.training
    model.eval()
    model.train()
    assert model.cost_agg.training


def test_freeze_unknown_module_is_an_error() -> None:
    model = las2.create_model("las2-h")
    with pytest.raises(ValueError, match="no module named"):
        freeze_base(model, ("encoder",))
