"""Resume after SIGKILL continues the same loss trajectory; SIGTERM / SIGINT save and exit cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
import torch
from train_helpers import CONFIGS, REPO, cli_command, losses, run_cli

pytestmark = [pytest.mark.skipif(os.name != "posix", reason="needs POSIX signals"), pytest.mark.slow]

# 40-step schedule, a checkpoint every 4 steps, TinyStereoNet at 64×128
ARGS = [
    str(CONFIGS / "cpu-tiny-stage1.yaml"),
    "steps=40",
    "checkpoint.every=4",
    "log.tensorboard=false",
    "log.progress=false",
    "data.train.0.num_samples=12",  # 3 steps per epoch: the resume crosses epoch boundaries
]


def _start(out, max_steps):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        cli_command("train", *ARGS, "--out", out, "--max-steps", str(max_steps)),
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_step(proc, out, step, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"training ended before step {step}: {proc.stderr.read()[-2000:]}")
        if losses(out) and max(losses(out)) >= step:
            return
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"step {step} not reached in {timeout} s")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run, in this process (same config, one thread: the same arithmetic)."""
    from las2.train.config import load_config
    from las2.train.trainer import Trainer

    out = tmp_path_factory.mktemp("reference")
    threads = torch.get_num_threads()
    try:
        Trainer(load_config(ARGS[0], ARGS[1:]), out, max_steps=14, log=lambda _: None).run()
    finally:
        torch.set_num_threads(threads)
    curve = losses(out)
    assert sorted(curve) == list(range(1, 15))
    return out, curve


def test_resume_after_sigkill_continues_the_same_trajectory(reference, tmp_path):
    ref_dir, ref = reference
    out = tmp_path / "killed"
    proc = _start(out, max_steps=40)
    _wait_for_step(proc, out, 6)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    ckpt = torch.load(out / "last.pt", weights_only=True)
    killed_at = max(losses(out))
    assert 4 <= ckpt["step"] <= killed_at < 40  # it really died mid-run, after a checkpoint
    res = run_cli("train", *ARGS, "--out", out, "--max-steps", "14", "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"resumed from {out / 'last.pt'} at step {ckpt['step']}" in res.stderr
    curve = losses(out)
    assert sorted(curve) == list(range(1, 15))  # records written after the checkpoint were replaced
    for step in range(1, 15):
        assert curve[step] == pytest.approx(ref[step], rel=1e-6, abs=1e-6), step
    final, ref_final = (torch.load(d / "last.pt", weights_only=True)["model"] for d in (out, ref_dir))
    for key in ref_final:
        torch.testing.assert_close(final[key], ref_final[key], rtol=1e-5, atol=1e-6)


def test_sigterm_saves_exits_cleanly_and_resumes(reference, tmp_path):
    _, ref = reference
    out = tmp_path / "stopped"
    proc = _start(out, max_steps=40)
    _wait_for_step(proc, out, 3)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr[-2000:]
    assert "Traceback" not in stderr and "SIGTERM received" in stderr
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["step"] == max(losses(out)) < 40  # saved at the step it stopped, not an older one
    res = run_cli("train", *ARGS, "--out", out, "--max-steps", "14", "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    curve = losses(out)
    assert [curve[s] for s in range(1, 15)] == [pytest.approx(ref[s], rel=1e-6, abs=1e-6) for s in range(1, 15)]


def test_sigint_saves_and_exits_cleanly(tmp_path):
    out = tmp_path / "interrupted"
    proc = _start(out, max_steps=40)
    _wait_for_step(proc, out, 2)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGINT, stderr[-2000:]
    assert "Traceback" not in stderr and "SIGINT received" in stderr
    assert torch.load(out / "last.pt", weights_only=True)["step"] == max(losses(out))


def test_resume_without_checkpoint_is_an_error(tmp_path):
    import argparse

    from las2.commands import train as command
    from las2.errors import CheckpointError

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    with pytest.raises(CheckpointError, match="last.pt"):
        command.run(parser.parse_args([*ARGS, "--out", str(tmp_path), "--max-steps", "2", "--resume"]))
