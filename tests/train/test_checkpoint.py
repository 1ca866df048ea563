"""Checkpoint files: atomic writes, weights_only loading, RNG round trip, exported weights."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from las2.errors import CheckpointError
from las2.train import checkpoint as C


def test_atomic_save_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "last.pt"
    C.save_atomic({"format": C.FORMAT, "version": 1, "x": torch.arange(3)}, path)
    C.save_atomic({"format": C.FORMAT, "version": 1, "x": torch.arange(5)}, path)
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]
    assert C.load_checkpoint(path)["x"].tolist() == [0, 1, 2, 3, 4]


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "last.pt"
    C.save_atomic({"format": C.FORMAT, "version": 1, "x": 1}, path)

    class Boom:
        def __reduce__(self):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        C.save_atomic({"format": C.FORMAT, "bad": Boom()}, path)
    assert C.load_checkpoint(path)["x"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_load_rejects_other_files(tmp_path):
    torch.save({"model": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a las2 training checkpoint"):
        C.load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        C.load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="not found"):
        C.load_checkpoint(tmp_path / "missing.pt")


def test_rng_round_trip_through_a_weights_only_file(tmp_path):
    torch.manual_seed(1)
    np.random.seed(2)
    random.seed(3)
    np.random.normal()  # leave a cached Gaussian in numpy's state
    state = C.capture_rng()
    C.save_atomic({"format": C.FORMAT, "version": 1, "rng": [state]}, tmp_path / "r.pt")
    expected = (torch.rand(3), np.random.rand(3), random.random(), np.random.normal())
    torch.manual_seed(99)
    np.random.seed(99)
    random.seed(99)
    C.restore_rng(C.load_checkpoint(tmp_path / "r.pt")["rng"][0])
    got = (torch.rand(3), np.random.rand(3), random.random(), np.random.normal())
    assert torch.equal(expected[0], got[0])
    np.testing.assert_array_equal(expected[1], got[1])
    assert expected[2] == got[2] and expected[3] == got[3]


def test_prune_periodic(tmp_path):
    for step in (10, 20, 30, 40):
        (tmp_path / f"step-{step:08d}.pt").write_bytes(b"x")
    C.prune_periodic(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step-00000030.pt", "step-00000040.pt"]


def test_exported_safetensors_load_into_create_model(tmp_path):
    import las2

    model = las2.create_model("las2-s")
    with torch.no_grad():
        next(model.parameters()).add_(1.0)
    C.save_weights_atomic(model.state_dict(), tmp_path / "last.safetensors", {"model": "las2-s"})
    again = las2.create_model("las2-s", weights=tmp_path / "last.safetensors")
    for (k, a), (_, b) in zip(model.state_dict().items(), again.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert C.read_model_state(tmp_path / "last.safetensors").keys() == model.state_dict().keys()


def test_periodic_link_keeps_its_content_when_last_is_replaced(tmp_path):
    last = tmp_path / "last.pt"
    C.save_atomic({"format": C.FORMAT, "version": 1, "step": 4}, last)
    C.link_or_copy(last, tmp_path / "step-00000004.pt")
    C.save_atomic({"format": C.FORMAT, "version": 1, "step": 5}, last)
    assert C.load_checkpoint(tmp_path / "step-00000004.pt")["step"] == 4
    assert C.load_checkpoint(last)["step"] == 5


def test_release_casts_to_fp16_and_loads(tmp_path):
    import las2
    from las2.train.release import main as release_main
    from las2.train.release import release_weights

    torch.manual_seed(0)
    model = las2.create_model("las2-s")
    src = tmp_path / "w.safetensors"
    from las2.train.checkpoint import save_weights_atomic

    save_weights_atomic(model.state_dict(), src, {})
    out = tmp_path / "release.safetensors"
    summary = release_weights(src, out, "las2-s", metadata={"stages": "1,2,3"})
    from safetensors import safe_open

    with safe_open(str(out), "pt") as f:
        meta = f.metadata()
        dtypes = {f.get_tensor(k).dtype for k in f.keys()}
    assert meta["model"] == "las2-s" and meta["dtype"] == "float16" and meta["stages"] == "1,2,3"
    assert torch.float16 in dtypes and torch.float32 not in dtypes
    assert summary["bytes"] < 0.55 * src.stat().st_size and 0 < summary["max_abs_rounding"] < 1e-2
    reloaded = las2.create_model("las2-s", weights=out)  # fp16 file → fp32 model
    ref = model.state_dict()
    for k, v in reloaded.state_dict().items():
        if v.is_floating_point():
            assert v.dtype == torch.float32
            torch.testing.assert_close(v, ref[k], atol=1e-2, rtol=1e-3)
    with pytest.raises(Exception, match="las2-m|blocks|expects"):
        release_weights(src, tmp_path / "bad.safetensors", "las2-m")
    assert release_main([str(src), str(tmp_path / "c.safetensors"), "--model", "las2-s", "--meta", "a=b"]) == 0
    with pytest.raises(SystemExit):
        release_main([str(src), str(tmp_path / "d.safetensors"), "--model", "las2-s", "--meta", "novalue"])


def test_release_averages_checkpoints(tmp_path):
    import las2
    from las2.train.checkpoint import save_weights_atomic
    from las2.train.release import average_states
    from las2.train.release import main as release_main

    torch.manual_seed(0)
    states = [las2.create_model("las2-s").state_dict() for _ in range(3)]
    paths = []
    for i, state in enumerate(states):
        paths.append(tmp_path / f"w{i}.safetensors")
        save_weights_atomic(state, paths[-1], {})
    out = tmp_path / "mean.safetensors"
    argv = [str(paths[0]), str(out), "--model", "las2-s", "--dtype", "fp32"]
    assert release_main([*argv, "--average", str(paths[1]), "--average", str(paths[2])]) == 0
    released = las2.create_model("las2-s", weights=out).state_dict()
    key = "fnet.backbone.patch_embed.proj.weight"
    assert key in released and not torch.equal(states[0][key], states[1][key])
    torch.testing.assert_close(released[key], (states[0][key] + states[1][key] + states[2][key]) / 3)
    ints = [k for k, v in states[0].items() if not v.is_floating_point()]
    assert ints and all(torch.equal(released[k], states[0][k]) for k in ints)
    from safetensors import safe_open

    with safe_open(str(out), "pt") as f:
        assert f.metadata()["averaged_checkpoints"] == "3"
    bad = dict(states[1])
    bad.pop(key)
    with pytest.raises(ValueError, match="different tensors"):
        average_states([states[0], bad])
