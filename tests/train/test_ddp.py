"""A 2-process CPU run (torchrun, gloo) matches a 1-process run with the same global batch; the smoke preset runs
on torchrun as shipped."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch
from train_helpers import CLI, CONFIGS, REPO, losses

pytestmark = pytest.mark.slow  # torchrun DDP processes

ARGS = [
    str(CONFIGS / "cpu-tiny-stage1.yaml"),
    "steps=8",
    "batch.total=4",
    "checkpoint.every=0",
    "log.tensorboard=false",
    "log.progress=false",
    "data.train.0.num_samples=16",  # 4 global batches per epoch: two epochs
    "model.channels_last=true",  # DDP's gradient buckets take the channels-last layout
]
GRAD_STRIDES = "Grad strides do not match bucket view strides"


def _single(out, per_device):
    from las2.train.config import load_config
    from las2.train.trainer import Trainer

    threads = torch.get_num_threads()
    try:
        Trainer(load_config(ARGS[0], [*ARGS[1:], f"batch.per_device={per_device}"]), out, log=lambda _: None).run()
    finally:
        torch.set_num_threads(threads)
    return losses(out), torch.load(out / "last.pt", weights_only=True)


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed is not available")
def test_two_gloo_processes_match_one_process(tmp_path):
    script = tmp_path / "las2_cli.py"
    script.write_text(CLI)
    out2 = tmp_path / "ddp"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        str(script), "train", *ARGS, "batch.per_device=2", "--out", str(out2),
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=150)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert "2 process(es)" in res.stderr and "batch 4 = 2 × 2 × 1" in res.stderr
    assert GRAD_STRIDES not in res.stderr
    curve2 = losses(out2)
    ckpt2 = torch.load(out2 / "last.pt", weights_only=True)
    assert ckpt2["data"]["world_size"] == 2 and len(ckpt2["rng"]) == 2

    curve1, ckpt1 = _single(tmp_path / "one", per_device=4)
    assert sorted(curve1) == sorted(curve2) == list(range(1, 9))
    for step in curve1:
        assert curve2[step] == pytest.approx(curve1[step], rel=1e-4), step
    for key, value in ckpt1["model"].items():
        torch.testing.assert_close(ckpt2["model"][key], value, rtol=1e-4, atol=1e-5, msg=key)

    # gradient accumulation (2 micro-batches of 2) is the same objective too
    curve_acc, ckpt_acc = _single(tmp_path / "accumulate", per_device=2)
    for step in curve1:
        assert curve_acc[step] == pytest.approx(curve1[step], rel=1e-4), step
    for key, value in ckpt1["model"].items():
        torch.testing.assert_close(ckpt_acc["model"][key], value, rtol=1e-4, atol=1e-5, msg=key)


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed is not available")
def test_smoke_preset_runs_on_four_processes_as_shipped(tmp_path):
    """las2:cpu-smoke with LAS2-S on 4 processes, no override: its batch of 4 is split 1 × 4, and no process
    prints torch's DDP warning about gradient strides (LAS2-S has C×1×1×k strip weights)."""
    script = tmp_path / "las2_cli.py"
    script.write_text(CLI)
    out = tmp_path / "smoke4"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "4",
        str(script), "train", "las2:cpu-smoke", "--out", str(out), "--max-steps", "1",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert "4 process(es)" in res.stderr and "batch 4 = 1 × 4 × 1 accumulation" in res.stderr
    assert GRAD_STRIDES not in res.stderr
    assert sorted(losses(out)) == [1]
    assert torch.load(out / "last.pt", weights_only=True)["data"]["world_size"] == 4
