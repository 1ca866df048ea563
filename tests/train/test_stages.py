"""Short stage 1 / 2 / 3 runs lower the loss; freezing, teachers, the interface for other architectures."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn
from train_helpers import CONFIGS, TINY, losses, read_metrics

from las2.train.config import load_config
from las2.train.trainer import Trainer


def _drop(curve: dict[int, float], n: int = 5) -> tuple[float, float]:
    values = [curve[k] for k in sorted(curve)]
    return float(np.mean(values[:n])), float(np.mean(values[-n:]))


@pytest.mark.slow
def test_stage1_lowers_the_loss(stage1_run):
    first, last = _drop(losses(stage1_run))
    assert last < 0.5 * first, (first, last)
    rec = read_metrics(stage1_run)[-1]
    assert {"loss", "epe", "lr", "grad_norm", "steps_per_s", "disp_final"} <= rec.keys()


def _window_means(curve: list[float], n: int = 10) -> tuple[float, float]:
    return float(np.mean(curve[:n])), float(np.mean(curve[-n:]))


@pytest.mark.slow
def test_stage2_lowers_the_loss(stage1_run, tmp_path, quiet_run):
    weights = stage1_run / "last.safetensors"
    # four samples seen every step, so the curve is not dominated by the variety of the scenes
    fast = [*TINY, "steps=30", "data.train.0.num_samples=4", "optim.lr=2e-3", f"model.weights={weights}"]
    cfg = load_config(CONFIGS / "cpu-tiny-stage2.yaml", fast)
    assert quiet_run(Trainer(cfg, tmp_path / "full")).step == 30
    recs = read_metrics(tmp_path / "full")
    first, last = _window_means([r["loss"] for r in recs])
    assert last < first, (first, last)
    assert all(0.0 <= r["feature"] <= 2.0 for r in recs)
    # the fixed teacher is the stage-1 network, unchanged by training
    from safetensors.torch import load_file

    ckpt = torch.load(tmp_path / "full" / "last.pt", weights_only=True)
    stage1 = load_file(str(weights))
    assert all(torch.equal(ckpt["teacher"][k], stage1[k]) for k in stage1)
    assert not all(torch.equal(ckpt["model"][k], stage1[k]) for k in stage1)
    # the feature-alignment term alone: the student learns to give the clean-input teacher's features
    cfg = load_config(CONFIGS / "cpu-tiny-stage2.yaml", [*fast, "optim.lr=5e-4", "loss.disparity_weight=0"])
    quiet_run(Trainer(cfg, tmp_path / "features"))
    first, last = _window_means([r["feature"] for r in read_metrics(tmp_path / "features")])
    assert last < first, (first, last)


@pytest.mark.slow
def test_stage3_with_folder_teacher_lowers_the_loss(stage1_run, pair_folder, tmp_path, quiet_run):
    from las2.data import build_dataset
    from las2.train.pseudo_label import FolderTeacher, generate_pseudo_labels

    pairs, teacher_dir = pair_folder
    labels = tmp_path / "labels"
    report = generate_pseudo_labels(build_dataset("folder", pairs), FolderTeacher(teacher_dir), labels, progress=False)
    assert len(report.rows) == 6 and 0.5 < report.means()["final"] < 1.0
    cfg = load_config(
        CONFIGS / "cpu-tiny-stage3.yaml",
        [
            *TINY,
            "steps=30",
            "optim.lr=2e-3",
            f"model.weights={stage1_run / 'last.safetensors'}",
            f"data.train.0.root={pairs}",
            f"data.train.0.labels={labels}",
            "checkpoint.every=0",
        ],
    )
    assert cfg.loss.clamp == 10.0
    result = quiet_run(Trainer(cfg, tmp_path / "run"))
    assert result.step == 30
    curve = losses(tmp_path / "run")
    first, last = _window_means([curve[k] for k in sorted(curve)])
    assert last < first, (first, last)
    assert max(curve.values()) <= 10.0 + 1e-5  # Σ M·min(ℓ, τ) / Σ M never exceeds τ


@pytest.mark.slow
def test_freeze_keeps_modules_fixed_then_trains_them(tmp_path, quiet_run):
    cfg = load_config(
        CONFIGS / "cpu-tiny-stage1.yaml",
        [*TINY, "steps=20", "model.freeze=[stem]", "model.freeze_steps=2", "checkpoint.every=1", "checkpoint.keep=10"],
    )
    quiet_run(Trainer(cfg, tmp_path, max_steps=4))
    states = {s: torch.load(tmp_path / f"step-{s:08d}.pt", weights_only=True)["model"] for s in (1, 2, 3, 4)}
    stem = [k for k in states[1] if k.startswith("stem.")]
    other = [k for k in states[1] if k.startswith("agg_in.") and states[1][k].is_floating_point()]
    assert all(torch.equal(states[1][k], states[2][k]) for k in stem)  # frozen for steps 1-2
    assert not all(torch.equal(states[1][k], states[2][k]) for k in other)
    assert not all(torch.equal(states[3][k], states[4][k]) for k in stem)  # trained from step 3 on


class OtherNet(nn.Module):
    """A minimal third architecture: one conv pair, correlation at full resolution, soft-argmax."""

    def __init__(self, max_disp: int = 32) -> None:
        super().__init__()
        self.feat = nn.Conv2d(3, 8, 3, padding=1)
        self.max_disp = max_disp

    def forward(self, left, right, test_mode: bool = False, kd_mode: bool = False):
        fl, fr = self.feat(left / 255.0), self.feat(right / 255.0)
        vol = torch.stack(
            [(fl * torch.nn.functional.pad(fr, (d, 0))[..., : fr.shape[-1]]).mean(1) for d in range(self.max_disp)],
            1,
        )
        disp = (vol.softmax(1) * torch.arange(self.max_disp, dtype=vol.dtype).view(1, -1, 1, 1)).sum(1, keepdim=True)
        if test_mode:
            return disp
        return ([disp], [fl], [fr]) if kd_mode else [disp]


@pytest.mark.slow
def test_trainer_accepts_any_model_following_the_interface(tmp_path, quiet_run):
    cfg = load_config(CONFIGS / "cpu-tiny-stage1.yaml", [*TINY, "steps=6", "checkpoint.every=0", "optim.lr=1e-2"])
    result = quiet_run(Trainer(cfg, tmp_path, model=OtherNet()))
    assert result.step == 6 and len(losses(tmp_path)) == 6
    # and through the config: model.factory builds any importable architecture
    cfg = load_config(
        CONFIGS / "cpu-tiny-stage2.yaml",
        [
            *TINY,
            "steps=2",
            "model.factory=las2.train.tiny_model:TinyStereoNet",
            "model.kwargs.c4=8",
            "model.kwargs.c8=16",
        ],
    )
    assert quiet_run(Trainer(cfg, tmp_path / "factory")).step == 2


def test_interface_errors_are_clear():
    from las2.errors import InputError
    from las2.train.interface import run_model

    class Bad(nn.Module):
        def forward(self, left, right, test_mode=False, kd_mode=False):
            return [left[:, :1, ::2, ::2]]

    x = torch.zeros(1, 3, 32, 64)
    with pytest.raises(InputError, match="full resolution"):
        run_model(Bad(), x, x)
    with pytest.raises(InputError, match="kd_mode"):
        run_model(Bad(), x, x, features=True)


def test_tiny_model_outputs():
    from las2.train.tiny_model import TinyStereoNet

    m = TinyStereoNet()
    x = torch.rand(2, 3, 64, 96) * 255
    preds, fl, fr = m(x, x, kd_mode=True)
    assert [tuple(p.shape) for p in preds] == [(2, 1, 64, 96)] * 2
    assert [tuple(f.shape) for f in fl] == [(2, 16, 16, 24), (2, 32, 8, 12)]
    assert m(x, x, test_mode=True).shape == (2, 1, 64, 96)


def test_teacher_modes():
    from las2.train.teacher import Teacher

    student = nn.Linear(2, 1)
    with torch.no_grad():
        student.weight.fill_(1.0)
    fixed, ema, copy = Teacher(student, "fixed"), Teacher(student, "ema", 0.9), Teacher(student, "copy", copy_every=2)
    with torch.no_grad():
        student.weight.fill_(3.0)
    for teacher in (fixed, ema, copy):
        teacher.update(student, step=1)
    assert fixed.model.weight.tolist() == [[1.0, 1.0]]
    assert ema.model.weight[0, 0].item() == pytest.approx(0.9 * 1.0 + 0.1 * 3.0)
    assert copy.model.weight[0, 0].item() == 1.0
    copy.update(student, step=2)
    assert copy.model.weight[0, 0].item() == 3.0
    assert not any(p.requires_grad for p in ema.model.parameters())


@pytest.mark.slow
def test_las2_h_from_m_with_the_base_frozen(tmp_path, quiet_run):
    import las2
    from las2.train.checkpoint import save_weights_atomic

    m_state = las2.create_model("las2-m").state_dict()
    save_weights_atomic(m_state, tmp_path / "m.safetensors", {})
    cfg = load_config(
        CONFIGS / "stage1-h.yaml",
        [
            *TINY,
            f"model.init_from={tmp_path / 'm.safetensors'}",
            "model.freeze_steps=1",
            "data.train=[{name: synthetic, num_samples: 4, height: 64, width: 128}]",
            "data.crop=[64,128]",
            "batch.total=2",
            "batch.per_device=2",
            "device=cpu",
            "amp=none",
            "threads=1",
            "data.num_workers=0",
            "val.every=0",
            "log.every=1",
            "steps=10",
            "checkpoint.every=1",
            "checkpoint.keep=5",
        ],
    )
    quiet_run(Trainer(cfg, tmp_path / "h", max_steps=2))
    step1, step2 = (torch.load(tmp_path / "h" / f"step-{s:08d}.pt", weights_only=True) for s in (1, 2))
    assert step1["loss_mode"] == "sequence"
    base = [k for k in step1["model"] if k.startswith(("fnet.", "cost_agg."))]
    assert base and all(torch.equal(step1["model"][k], m_state[k]) for k in base)  # M's weights, frozen
    assert not all(torch.equal(step1["model"][k], step2["model"][k]) for k in base if "weight" in k)
    rec = read_metrics(tmp_path / "h")[0]
    assert {"disp_init", "disp_iters"} <= rec.keys()


@pytest.mark.slow
def test_bf16_autocast_on_cpu_falls_back_where_not_native_and_fp16_needs_cuda(tmp_path, quiet_run, monkeypatch):
    from las2.deploy import precision
    from las2.errors import InputError

    args = [*TINY, "amp=bf16", "steps=2", "data.train.0.num_samples=4"]
    monkeypatch.setattr(precision, "cpu_bf16_support", lambda: (True, "native bf16 instructions: amx_bf16"))
    trainer = Trainer(load_config(CONFIGS / "cpu-tiny-stage1.yaml", args), tmp_path / "bf16")
    assert quiet_run(trainer).step == 2
    assert trainer.amp == "bf16" and trainer.amp_dtype == torch.bfloat16
    assert all(np.isfinite(v) for v in losses(tmp_path / "bf16").values())

    monkeypatch.setattr(precision, "cpu_bf16_support", lambda: (False, "simulated CPU without AMX-BF16"))
    trainer = Trainer(load_config(CONFIGS / "cpu-tiny-stage1.yaml", args), tmp_path / "fallback")
    with pytest.warns(precision.PrecisionFallbackWarning, match="amp bf16 falls back to fp32 for training: simulated"):
        assert quiet_run(trainer).step == 2
    assert trainer.amp == "none" and trainer.amp_dtype is None
    assert all(np.isfinite(v) for v in losses(tmp_path / "fallback").values())

    cfg = load_config(CONFIGS / "cpu-tiny-stage1.yaml", [*TINY, "amp=fp16"])
    with pytest.raises(InputError, match="fp16 needs CUDA"):
        quiet_run(Trainer(cfg, tmp_path / "fp16"))
