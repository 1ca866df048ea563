"""Checkpoint formats, variant detection and backbone initialisation."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

import las2
from las2.errors import CheckpointError
from las2.models.weights import convert_timm_fasternet, describe_state_dict, init_backbone_from_timm


@pytest.fixture(scope="module")
def s_state() -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    model = las2.create_model("las2-s")
    for p in model.parameters():
        p.data.normal_(0, 0.02)
    return {k: v.clone() for k, v in model.state_dict().items()}


def _assert_loaded(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    for key, value in model.state_dict().items():
        assert torch.equal(value, state[key].to(value.dtype)), key


@pytest.mark.parametrize("wrapper", ["plain", "model", "state_dict", "module_prefix", "model_and_prefix"])
def test_pth_layouts(tmp_path: Path, s_state, wrapper: str) -> None:
    payload: object = dict(s_state)
    if "prefix" in wrapper:
        payload = {f"module.{k}": v for k, v in s_state.items()}
    if wrapper.startswith("model"):
        payload = {"model": payload, "epoch": 3}
    elif wrapper == "state_dict":
        payload = {"state_dict": payload}
    path = tmp_path / "ckpt.pth"
    torch.save(payload, path)
    _assert_loaded(las2.create_model("las2-s", weights=path), s_state)


def test_safetensors_fp16(tmp_path: Path, s_state) -> None:
    path = tmp_path / "w.safetensors"
    half = {k: (v.half() if v.is_floating_point() else v) for k, v in s_state.items()}
    save_file(half, str(path))
    model = las2.create_model("las2-s", weights=path)
    assert next(model.parameters()).dtype == torch.float32
    _assert_loaded(model, half)


def test_pickled_objects_are_refused(tmp_path: Path) -> None:
    class Evil:
        def __reduce__(self):
            return (print, ("executed",))

    path = tmp_path / "evil.pth"
    with open(path, "wb") as f:
        pickle.dump({"model": Evil()}, f, protocol=2)
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        las2.create_model("las2-s", weights=path)


def test_other_variant_fails_with_one_sentence(tmp_path: Path) -> None:
    path = tmp_path / "m.safetensors"
    save_file(las2.create_model("las2-m").state_dict(), str(path))
    with pytest.raises(CheckpointError) as info:
        las2.create_model("las2-s", weights=path)
    assert str(info.value) == "checkpoint is LAS2-M (30 aggregation blocks); las2-s expects 9"


def test_missing_and_unexpected_keys_are_listed(tmp_path: Path, s_state) -> None:
    state = dict(s_state)
    del state["refine_3.block.0.weight"]
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(CheckpointError) as info:
        las2.load_weights(las2.create_model("las2-s"), state)
    message = str(info.value)
    assert "missing keys: refine_3.block.0.weight" in message
    assert "unexpected keys: extra.weight" in message


def test_missing_file_and_garbage_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not found"):
        las2.create_model("las2-s", weights=tmp_path / "nope.pth")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        las2.create_model("las2-s", weights=bad)


def test_describe_variants() -> None:
    assert describe_state_dict(las2.create_model("las2-l").state_dict()) == ("LAS2-L (58 aggregation blocks)", 58)


def test_registry_names() -> None:
    assert {"las2-s", "las2-m", "las2-l"} <= set(las2.list_models())
    assert type(las2.create_model("LAS2_S")).__name__ == "LAS2"
    with pytest.raises(ValueError, match="unknown model"):
        las2.create_model("las2-xl")


def _fabricated_timm_fasternet_t0(seed: int = 0) -> dict[str, torch.Tensor]:
    """A state dict laid out as timm's fasternet_t0 classifier (stages.<i>..., plus head layers)."""
    torch.manual_seed(seed)
    backbone = las2.create_model("las2-s").fnet.backbone.state_dict()
    timm_like = {}
    for key, value in backbone.items():
        new_key = key.replace("stages_", "stages.", 1) if key.startswith("stages_") else key
        timm_like[new_key] = torch.randn_like(value.float()).to(value.dtype) if value.is_floating_point() else value
    timm_like["conv_head.weight"] = torch.randn(1280, 320, 1, 1)
    timm_like["classifier.weight"] = torch.randn(1000, 1280)
    timm_like["classifier.bias"] = torch.randn(1000)
    return timm_like


def test_backbone_init_from_timm_layout() -> None:
    timm_sd = _fabricated_timm_fasternet_t0()
    model = las2.create_model("las2-s")
    before_head = model.refine_3.block[0].weight.clone()
    copied = init_backbone_from_timm(model, timm_sd)
    assert len(copied) == len(model.fnet.backbone.state_dict())
    torch.testing.assert_close(
        model.fnet.backbone.stages_2.blocks[3].mlp[0].weight, timm_sd["stages.2.blocks.3.mlp.0.weight"]
    )
    assert torch.equal(model.refine_3.block[0].weight, before_head)
    assert not any(k.startswith("fnet.backbone.classifier") for k in convert_timm_fasternet(timm_sd))


def test_backbone_init_via_create_model(tmp_path: Path) -> None:
    path = tmp_path / "fasternet_t0.pth"
    timm_sd = _fabricated_timm_fasternet_t0(1)
    torch.save(timm_sd, path)
    model = las2.create_model("las2-m", backbone_weights=path)
    torch.testing.assert_close(model.fnet.backbone.patch_embed.proj.weight, timm_sd["patch_embed.proj.weight"])


def test_backbone_init_rejects_wrong_layout() -> None:
    with pytest.raises(CheckpointError, match="do not fit the backbone"):
        init_backbone_from_timm(las2.create_model("las2-s"), {"patch_embed.proj.weight": torch.zeros(40, 3, 4, 4)})


def test_hub_spec_without_huggingface_hub(monkeypatch) -> None:
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name.startswith("huggingface_hub"):
            raise ImportError("no hub")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(CheckpointError, match="huggingface_hub"):
        las2.create_model("las2-s", weights="hf:official/las2-s")


def test_variant_of_names_the_registry_model() -> None:
    from las2.models.weights import variant_of

    assert variant_of(las2.create_model("las2-s").state_dict()) == "las2-s"
    assert variant_of(las2.create_model("las2-m").state_dict()) == "las2-m"
    assert variant_of(las2.create_model("las2-h").state_dict()) == "las2-h"
    assert variant_of({"fnet.x": torch.zeros(1)}) is None
