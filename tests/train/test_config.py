"""Presets, inheritance, overrides, batch arithmetic and the one-cycle schedule."""

from __future__ import annotations

from pathlib import Path

import pytest

from las2.errors import InputError
from las2.train.config import apply_overrides, load_config
from las2.train.schedule import OneCycleSchedule

CONFIGS = Path(__file__).resolve().parents[2] / "las2" / "configs"
STEPS = {1: 200_000, 2: 50_000, 3: 200_000}


@pytest.mark.parametrize("stage", [1, 2, 3])
@pytest.mark.parametrize("variant", ["s", "m", "l", "h"])
def test_paper_presets(stage, variant):
    cfg = load_config(CONFIGS / f"stage{stage}-{variant}.yaml")
    assert cfg.stage == stage and cfg.steps == STEPS[stage]
    assert cfg.model.name == f"las2-{variant}"
    assert cfg.optim.lr == pytest.approx(2e-4) and cfg.optim.anneal == "linear"
    assert cfg.batch.total == 128
    assert cfg.data.crop == [384, 768] and cfg.data.max_disp == 192
    assert cfg.loss.type == ("sequence" if variant == "h" else "final")
    assert cfg.loss.gamma == pytest.approx(0.9)
    assert cfg.loss.clamp == (10.0 if stage == 3 else None)
    for world in (1, 2, 4, 8):  # batch 128 = per-device × devices × accumulation
        assert cfg.batch.per_device * world * cfg.accumulation(world) == 128
    if stage == 2:
        assert cfg.teacher.mode == "fixed" and cfg.model.weights == f"runs/stage1-{variant}/last.safetensors"
    if stage == 1 and variant == "h":
        assert cfg.model.init_from and "stage1-m" in cfg.model.init_from
        assert cfg.model.freeze == ["fnet", "cost_agg"] and cfg.model.freeze_steps == 100_000
    else:
        assert cfg.model.freeze_steps == 0


def test_cpu_presets_load():
    for name in ("cpu-smoke", "cpu-tiny-stage1", "cpu-tiny-stage2", "cpu-tiny-stage3"):
        cfg = load_config(CONFIGS / f"{name}.yaml")
        assert cfg.device == "cpu" and cfg.amp == "none"
    assert load_config(CONFIGS / "cpu-smoke.yaml").model.name == "las2-s"


def test_smoke_preset_splits_its_batch_over_1_2_and_4_processes():
    """Without batch.per_device the total is split over the processes, so torchrun needs no override."""
    cfg = load_config("las2:cpu-smoke")
    assert cfg.batch.per_device is None
    for world, per_device in ((1, 4), (2, 2), (4, 1)):
        assert cfg.per_device(world) == per_device and cfg.accumulation(world) == 1
    with pytest.raises(InputError, match=r"batch.total=4 cannot be split over 3 process\(es\)"):
        cfg.accumulation(3)
    given = load_config("las2:cpu-smoke", ["batch.per_device=1"])  # a given per_device accumulates
    assert given.per_device(2) == 1 and given.accumulation(2) == 2
    assert load_config("las2:cpu-smoke", ["batch.per_device='2'"]).batch.per_device == 2  # YAML strings coerced
    with pytest.raises(InputError, match="must be positive"):
        load_config("las2:cpu-smoke", ["batch.per_device=0"])


def test_overrides_and_types():
    cfg = load_config(
        CONFIGS / "cpu-tiny-stage1.yaml",
        ["optim.lr=1e-3", "batch.per_device=1", "data.train.0.num_samples=8", "model.kwargs.c4=8", "data.crop=[32,64]"],
    )
    assert cfg.optim.lr == pytest.approx(1e-3) and isinstance(cfg.optim.lr, float)
    assert cfg.batch.per_device == 1 and cfg.accumulation(1) == 4
    assert cfg.data.train[0]["num_samples"] == 8 and cfg.model.kwargs == {"c4": 8}
    assert cfg.data.crop == [32, 64]
    tree = apply_overrides({"a": [{"b": 1}]}, ["a.1.b=2", "c.d=x"])
    assert tree == {"a": [{"b": 1}, {"b": 2}], "c": {"d": "x"}}


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("optim.lrr=1", "unknown config key"),
        ("stage=4", "stage must be"),
        ("data.crop=[100,200]", "multiples of 32"),
        ("teacher.mode=magic", "teacher.mode"),
        ("optim.lr=fast", "must be a number"),
        ("nonsense", "key=value"),
    ],
)
def test_bad_config_is_a_clear_error(override, fragment):
    with pytest.raises(InputError, match=fragment):
        load_config(CONFIGS / "cpu-tiny-stage1.yaml", [override])


def test_batch_that_does_not_divide():
    cfg = load_config(CONFIGS / "stage1-m.yaml", ["batch.per_device=24"])
    with pytest.raises(InputError, match="not a multiple"):
        cfg.accumulation(1)


def test_base_inheritance(tmp_path):
    (tmp_path / "a.yaml").write_text("steps: 7\noptim: {lr: 0.5, grad_clip: 2.0}\n")
    (tmp_path / "b.yaml").write_text(
        "base: a.yaml\noptim: {lr: 0.1}\ndata: {train: [{name: synthetic, num_samples: 2}]}\n"
    )
    cfg = load_config(tmp_path / "b.yaml")
    assert cfg.steps == 7 and cfg.optim.lr == pytest.approx(0.1) and cfg.optim.grad_clip == 2.0
    (tmp_path / "c.yaml").write_text("base: c.yaml\n")
    with pytest.raises(InputError, match="loops"):
        load_config(tmp_path / "c.yaml")


def test_env_var_paths(monkeypatch):
    from las2.train.config import expand_path

    monkeypatch.setenv("LAS2_DATA", "/data")
    assert expand_path("${LAS2_DATA}/SceneFlow") == "/data/SceneFlow"
    monkeypatch.delenv("LAS2_DATA")
    with pytest.raises(InputError, match="not set"):
        expand_path("${LAS2_DATA}/SceneFlow")


def test_one_cycle_schedule():
    s = OneCycleSchedule(peak=2e-4, total=1000, pct_start=0.1, div_factor=25, final_div_factor=1e4)
    assert s.lr(0) == pytest.approx(2e-4 / 25)
    assert s.lr(50) == pytest.approx(2e-4 / 25 + 0.5 * (2e-4 - 2e-4 / 25))
    assert s.lr(100) == pytest.approx(2e-4)
    assert s.lr(999) == pytest.approx(2e-4 / 25 / 1e4)
    lrs = [s.lr(i) for i in range(100, 1000)]
    assert all(a >= b for a, b in zip(lrs, lrs[1:], strict=False))
    c = OneCycleSchedule(peak=1.0, total=101, pct_start=0.0, div_factor=1, final_div_factor=1e9, anneal="cos")
    assert c.lr(50) == pytest.approx(0.5, abs=1e-6)
