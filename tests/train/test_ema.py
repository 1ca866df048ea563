"""The student's weight average (``ema.decay``): the update, its checkpoints, resuming and releasing it."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from train_helpers import CONFIGS, TINY

from las2.errors import CheckpointError, InputError
from las2.train import checkpoint as C
from las2.train.ema import ModelEma, ema_update


def test_ema_update_is_the_exponential_average_and_copies_buffers():
    torch.manual_seed(0)
    source, average = nn.BatchNorm1d(3), nn.BatchNorm1d(3)
    with torch.no_grad():
        source.weight.uniform_(-1, 1)
        source.running_mean.uniform_(-1, 1)
    before = average.weight.detach().clone()
    ema_update(average, source, decay=0.75)
    torch.testing.assert_close(average.weight, 0.75 * before + 0.25 * source.weight)
    assert torch.equal(average.running_mean, source.running_mean)
    ema = ModelEma(source, 0.5)
    assert not any(p.requires_grad for p in ema.model.parameters()) and not ema.model.training
    with pytest.raises(ValueError, match="decay"):
        ModelEma(source, 1.0)


ARGS = [*TINY, "steps=6", "checkpoint.every=1", "checkpoint.keep=10", "data.train.0.num_samples=12"]


def _train(out, extra, max_steps=None, resume=None):
    from las2.train.config import load_config
    from las2.train.trainer import Trainer

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = load_config(CONFIGS / "cpu-tiny-stage1.yaml", [*ARGS, *extra])
        return Trainer(cfg, out, max_steps=max_steps, resume=resume, log=lambda _: None).run()
    finally:
        torch.set_num_threads(threads)


@pytest.mark.slow
def test_training_keeps_the_average_of_every_step_and_resumes_it(tmp_path):
    decay = 0.6
    _train(tmp_path / "full", [f"ema.decay={decay}"])
    full = tmp_path / "full"
    states = [C.load_checkpoint(full / f"step-{k:08d}.pt") for k in range(1, 7)]
    for prev, cur in zip(states, states[1:], strict=False):
        for key, value in cur["ema"].items():
            if value.is_floating_point() and key in dict(cur["model"]):
                want = decay * prev["ema"][key] + (1 - decay) * cur["model"][key]
                if "running" in key:
                    want = cur["model"][key]
                torch.testing.assert_close(value, want, rtol=1e-5, atol=1e-6)
    last = states[-1]
    differs = [k for k, v in last["ema"].items() if v.is_floating_point() and not torch.equal(v, last["model"][k])]
    assert differs, "the average should lag the trained weights"
    from las2.models.weights import load_checkpoint_file

    saved = load_checkpoint_file(full / C.EMA_WEIGHTS)
    assert all(torch.equal(saved[k], last["ema"][k]) for k in last["ema"])

    part = tmp_path / "part"
    _train(part, [f"ema.decay={decay}"], max_steps=3)
    _train(part, [f"ema.decay={decay}"], resume="auto")
    resumed = C.load_checkpoint(part / C.LAST)
    for key, value in last["ema"].items():
        torch.testing.assert_close(resumed["ema"][key], value, rtol=1e-5, atol=1e-6)


def test_release_takes_the_average_and_refuses_runs_without_one(tmp_path):
    from las2.train.release import release_weights

    _train(tmp_path / "run", ["ema.decay=0.5"], max_steps=2)
    ckpt = C.load_checkpoint(tmp_path / "run" / C.LAST)
    with pytest.raises(CheckpointError, match="no weight average"):
        C.read_model_state(tmp_path / "run" / C.LAST_WEIGHTS, ema=True)
    assert C.read_model_state(tmp_path / "run" / C.LAST, ema=True).keys() == ckpt["ema"].keys()
    _train(tmp_path / "plain", [], max_steps=1)
    assert C.load_checkpoint(tmp_path / "plain" / C.LAST)["ema"] is None
    assert not (tmp_path / "plain" / C.EMA_WEIGHTS).exists()
    with pytest.raises(CheckpointError, match="no weight average"):
        release_weights(tmp_path / "plain" / C.LAST, tmp_path / "x.safetensors", "las2-s", ema=True)


def test_ema_decay_is_checked():
    from las2.train.config import load_config

    with pytest.raises(InputError, match="ema.decay"):
        load_config(CONFIGS / "cpu-tiny-stage1.yaml", ["ema.decay=1.5"])
