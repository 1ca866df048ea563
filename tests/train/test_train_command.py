"""`las2 train` with the real LAS2-S on the CPU smoke preset: checkpoint, resume, logs, validation."""

from __future__ import annotations

import argparse

import pytest
import torch
from train_helpers import CONFIGS, losses, read_metrics

from las2.commands import train as command


def _run(argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    threads = torch.get_num_threads()
    try:
        return command.run(parser.parse_args([str(a) for a in argv]))
    finally:
        torch.set_num_threads(threads)


@pytest.mark.slow
def test_cpu_smoke_with_las2_s_saves_and_resumes(tmp_path, capsys):
    out = tmp_path / "smoke"
    common = [CONFIGS / "cpu-smoke.yaml", "log.progress=false", "log.image_every=1", "val.every=2", "val.max_samples=1"]
    assert _run([*common, "--out", out, "--max-steps", "2"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "last.pt" in names and "last.safetensors" in names and "config.yaml" in names
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["step"] == 2 and ckpt["data"] == {"epoch": 0, "offset": 8, "world_size": 1}
    assert any(isinstance(v, torch.Tensor) for v in ckpt["rng"][0].values())
    assert _run([*common, "--out", out, "--max-steps", "3", "--resume"]) == 0
    err = capsys.readouterr().err
    assert "resumed from" in err and "at step 2" in err and "LAS2 (6.04 M parameters)" in err
    assert sorted(losses(out)) == [1, 2, 3]
    val = [r["val"] for r in read_metrics(out) if "val" in r]
    assert val and {"epe", "bad1.0", "bad3.0"} <= set(val[0]["synthetic-val"])
    # the exported weights load into the registry model
    import las2

    model = las2.create_model("las2-s", weights=out / "last.safetensors")
    final = torch.load(out / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(model.state_dict()[k], v) for k, v in final.items())
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))


def test_print_config_and_overrides(capsys):
    assert _run([CONFIGS / "stage1-h.yaml", "batch.per_device=4", "--print-config", "--set", "optim.lr=1e-4"]) == 0
    text = capsys.readouterr().out
    assert "name: las2-h" in text and "per_device: 4" in text and "freeze_steps: 100000" in text
    assert "lr: 0.0001" in text


def test_nothing_to_do_when_the_checkpoint_is_past_max_steps(tmp_path, capsys):
    args = [CONFIGS / "cpu-tiny-stage1.yaml", "log.progress=false", "log.tensorboard=false", "--out", tmp_path]
    assert _run([*args, "--max-steps", "1"]) == 0
    assert _run([*args, "--max-steps", "1", "--resume"]) == 0
    assert "nothing to do" in capsys.readouterr().err


@pytest.mark.parametrize("bad, fragment", [("--max-steps=0", "at least 1"), ("optim.nope=1", "unknown config key")])
def test_user_errors(tmp_path, bad, fragment):
    from las2.errors import InputError

    with pytest.raises(InputError, match=fragment):
        _run([CONFIGS / "cpu-tiny-stage1.yaml", bad, "--out", tmp_path])
