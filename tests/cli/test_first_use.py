"""What a new user hits first: the variant read from the checkpoint, the shipped default model, large disparities,
and bad input that must give one ``las2: error:`` line (exit 2, no traceback, no output written)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import las2
from las2.errors import CheckpointError, InputError
from las2.models.pretrained import default_model, default_weights


def las2_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "las2.cli", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


def assert_one_error_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit 2, no traceback, stderr is exactly one ``las2: error:`` line containing every needle."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(lines) == 1 and lines[0].startswith("las2: error: "), proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("pair")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
    Image.fromarray(img).save(folder / "left.png")
    Image.fromarray(np.roll(img, -3, axis=1)).save(folder / "right.png")
    return folder


@pytest.fixture(scope="module")
def m_checkpoint(tmp_path_factory) -> Path:
    """A LAS2-M state dict saved as the authors' ``LAS2_M.pth`` is (plain ``torch.save``)."""
    path = tmp_path_factory.mktemp("ckpt") / "LAS2_M.pth"
    torch.manual_seed(0)
    torch.save(las2.create_model("las2-m").state_dict(), path)
    return path


# ------------------------------------------------------------------ 1: the variant comes from the checkpoint
def test_predict_with_only_weights_uses_the_checkpoints_variant(pair_dir: Path, m_checkpoint: Path, tmp_path) -> None:
    out = tmp_path / "out"
    proc = las2_cli(
        "predict", str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", str(out), "--weights",
        str(m_checkpoint), "--device", "cpu", "--save", "npy",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "model las2-m" in proc.stderr and "variant read from the checkpoint" in proc.stderr
    assert np.load(out / "left_disp.npy").shape == (64, 96)


def test_model_contradicting_the_checkpoint_is_one_line_naming_both(pair_dir: Path, m_checkpoint: Path) -> None:
    left, right = str(pair_dir / "left.png"), str(pair_dir / "right.png")
    proc = las2_cli("predict", left, right, "--weights", str(m_checkpoint), "--model", "las2-s", "--device", "cpu")
    assert_one_error_line(proc, "LAS2-M", "las2-s")
    # hf:official/<variant> is known before any download (HF_HUB_OFFLINE=1: a download attempt would fail)
    proc = las2_cli("predict", left, right, "--weights", "hf:official/las2-m", "--model", "las2-s")
    assert_one_error_line(proc, "las2-m", "las2-s")


def test_export_and_the_api_infer_the_variant_too(m_checkpoint: Path, tmp_path) -> None:
    # export reads the variant (las2-m) from the checkpoint, then refuses --iters for a feed-forward model
    proc = las2_cli("export", "--weights", str(m_checkpoint), "--iters", "2", "-o", str(tmp_path / "m.onnx"))
    assert_one_error_line(proc, "las2-m is feed-forward")
    assert not (tmp_path / "m.onnx").exists()
    matcher = las2.StereoMatcher(weights=m_checkpoint, optimize=False)
    assert matcher.model_name == "las2-m" and type(matcher.model).__name__ == "LAS2"
    with pytest.raises(CheckpointError, match="LAS2-M .* las2-l"):
        las2.StereoMatcher("las2-l", weights=m_checkpoint)


@pytest.mark.slow
def test_demo_with_only_weights_uses_the_checkpoints_variant(m_checkpoint: Path, tmp_path, capsys) -> None:
    from las2.cli import main

    assert main(["demo", "-o", str(tmp_path), "--weights", str(m_checkpoint), "--device", "cpu"]) == 0
    assert "model:   las2-m" in capsys.readouterr().out


# ------------------------------------------------------------------ 2: the API's default is the shipped model
def test_stereo_matcher_without_arguments_is_the_shipped_model_on_the_fast_path() -> None:
    shipped = default_weights(default_model())
    if shipped is None:
        pytest.skip("no trained weights ship with this build")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "random initialisation" warning
        matcher = las2.StereoMatcher()
    assert matcher.model_name == default_model()
    assert matcher.weights_description == f"shipped default weights {shipped.name}"
    assert matcher.optimized and type(matcher.model).__name__ == "InferenceModel"
    plain = las2.StereoMatcher(optimize=False)
    assert not plain.optimized and type(plain.model).__name__ == "LAS2"
    assert type(las2.create_model(default_model())).__name__ == "LAS2"  # create_model stays the plain model
    module = las2.create_model("las2-s")
    assert las2.StereoMatcher(module).model is module  # a given module is used as given


# ------------------------------------------------------------------ 5: scenes with disparities above 192 px
def test_max_disp_and_scale_recover_disparities_above_the_model_range() -> None:
    if default_weights(default_model()) is None:
        pytest.skip("needs the shipped trained weights")
    from skimage import data

    texture = np.asarray(Image.fromarray(data.stereo_motorcycle()[0]).resize((1482, 1000), Image.BICUBIC))
    height, width, shift = 96, 640, 200  # a fronto-parallel plane 200 px away: beyond the model's 192 px
    strip = texture[400 : 400 + height, : width + shift].astype(np.float32)
    left, right = strip[:, :width], strip[:, shift : shift + width]  # right(x - 200) = left(x)
    matcher = las2.StereoMatcher()
    inside = (slice(None), slice(shift + 8, width - 8))  # pixels whose match is inside the right view
    plain = matcher.predict(left, right)
    assert np.abs(plain.disparity[inside] - shift).mean() > 100  # out of range: wrong
    for kwargs in ({"max_disp": 400}, {"scale": 0.5}):
        result = matcher.predict(left, right, **kwargs)
        assert result.disparity.shape == result.confidence.shape == (height, width)
        assert np.abs(result.disparity[inside] - shift).mean() < 6, kwargs
    with pytest.raises(InputError, match="not both"):
        matcher.predict(left, right, scale=0.5, max_disp=400)
    with pytest.raises(InputError, match="scale"):
        matcher.predict(left, right, scale=1.5)


def test_predict_scale_option_keeps_the_input_resolution(pair_dir: Path, tmp_path) -> None:
    big = np.asarray(Image.open(pair_dir / "left.png").resize((192, 128)))
    Image.fromarray(big).save(tmp_path / "l.png")
    Image.fromarray(np.roll(big, -6, axis=1)).save(tmp_path / "r.png")
    out = tmp_path / "out"
    proc = las2_cli(
        "predict", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "-o", str(out), "--max-disp", "384",
        "--save", "npy", "--device", "cpu",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert np.load(out / "l_disp.npy").shape == (128, 192)
    proc = las2_cli("predict", str(pair_dir / "left.png"), str(pair_dir / "right.png"), "--max-disp", "1000")
    assert_one_error_line(proc, "under the 32 px minimum")


# ------------------------------------------------------------------ 6-12: one line, exit 2, nothing written
def _bad_cases(tmp: Path, pair: Path) -> dict[str, tuple[list[str], list[str]]]:
    left, right = str(pair / "left.png"), str(pair / "right.png")
    (tmp / "existing").write_text("x")
    calib = tmp / "calib.txt"
    calib.write_text("cam0=[100 0 40; 0 100 30; 0 0 1]\ndoffs=0\nbaseline=100\nwidth=741\nheight=497\n")
    ply = ["--save", "ply", "--fx", "100", "--cx", "40", "--cy", "30", "--baseline", "0.1"]
    return {
        "device tpu": (["predict", left, right, "--device", "tpu"], ["unknown device 'tpu'"]),
        "output is a file": (["predict", left, right, "-o", str(tmp / "existing")], ["is not a directory"]),
        "output under a file": (["predict", left, right, "-o", str(tmp / "existing" / "sub")], ["cannot write"]),
        "opset 99": (["export", "--opset", "99", "-o", str(tmp / "x.onnx")], ["--opset", "99"]),
        "eval sgbm max-disp": (
            ["eval", "--model", "sgbm", "--max-disp", "1000000", "--dataset", "real-mix", "--root", str(tmp)],
            ["--max-disp", "1024"],
        ),
        "iters huge": (["predict", left, right, "--iters", "100000"], ["--iters"]),
        "threads huge": (["predict", left, right, "--threads", "100000"], ["--threads"]),
        "bench size huge": (["bench", "--size", "100000x100000"], ["--size"]),
        "bench runs": (["bench", "--runs", "0"], ["--runs"]),
        "export size huge": (["export", "--height", "65536", "-o", str(tmp / "x.onnx")], ["--height"]),
        "max-depth": (["predict", left, right, *ply, "--max-depth", "-5"], ["--max-depth", "> 0"]),
        "fx": (["predict", left, right, *ply[:2], "--fx", "-100", *ply[4:]], ["--fx", "> 0"]),
        "baseline": (["predict", left, right, *ply[:-1], "0"], ["--baseline", "> 0"]),
        "vmin >= vmax": (["predict", left, right, "--vmin", "100", "--vmax", "10"], ["--vmin", "--vmax"]),
        "predict threads 0": (["predict", left, right, "--threads", "0"], ["--threads must be between 1 and"]),
        "bench threads 0": (["bench", "--threads", "0"], ["--threads must be between 1 and"]),
        "tolerance": (["export", "--tolerance", "-1", "-o", str(tmp / "x.onnx")], ["--tolerance", ">= 0"]),
        "sgbm weights": (["predict", left, right, "--model", "sgbm", "--weights", "X"], ["sgbm", "X"]),
        "eval sgbm weights": (
            ["eval", "--model", "sgbm", "--weights", "X", "--dataset", "real-mix", "--root", str(tmp)],
            ["sgbm", "X"],
        ),
        "calibration size": (
            ["predict", left, right, "--save", "ply", "--calib", str(calib)],
            ["741×497", "96×64"],
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "device tpu",
        "output is a file",
        "output under a file",
        "opset 99",
        "eval sgbm max-disp",
        "iters huge",
        "threads huge",
        "bench size huge",
        "bench runs",
        "export size huge",
        "max-depth",
        "fx",
        "baseline",
        "vmin >= vmax",
        "predict threads 0",
        "bench threads 0",
        "tolerance",
        "sgbm weights",
        "eval sgbm weights",
        "calibration size",
    ],
)
def test_bad_input_is_one_line_before_any_model_is_loaded(case: str, pair_dir: Path, tmp_path: Path) -> None:
    args, needles = _bad_cases(tmp_path, pair_dir)[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = las2_cli(*args, cwd=tmp_path)
    assert_one_error_line(proc, *needles)  # one line: the "las2 predict: model ..." line never came
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output folder or file appeared


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_output_on_a_pseudo_file_system(pair_dir: Path) -> None:
    proc = las2_cli("predict", str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", "/proc/nope")
    assert_one_error_line(proc, "cannot write to the output directory /proc/nope")


# ------------------------------------------------------------------ 10: unreadable checkpoints
def test_unreadable_checkpoints_are_one_line_of_our_own(pair_dir: Path, tmp_path: Path) -> None:
    import argparse

    from las2.models.weights import read_state_dict

    state = {"cost_agg.weight": torch.zeros(64, 64)}
    torch.save(state, tmp_path / "full.pth")
    data = (tmp_path / "full.pth").read_bytes()
    (tmp_path / "cut.pth").write_bytes(data[: len(data) // 2])
    (tmp_path / "cut_early.pth").write_bytes(data[:100])
    torch.save({"model": state, "args": argparse.Namespace(lr=1)}, tmp_path / "pickled.pth")
    (tmp_path / "model.bin").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "graph.onnx").write_bytes(b"\x08\x07\x12\x07pytorch")
    (tmp_path / "empty.pth").write_bytes(b"")
    (tmp_path / "cut.safetensors").write_bytes(b'\x40\x00\x00\x00\x00\x00\x00\x00{"a": {')
    cases = {
        "cut.pth": "truncated or corrupt",
        "cut_early.pth": "truncated or corrupt",
        "pickled.pth": "pickled Python objects",
        "model.bin": "neither a PyTorch checkpoint",
        "graph.onnx": "ONNX graph",
        "empty.pth": "empty",
        "cut.safetensors": "truncated or corrupt",
    }
    for name, needle in cases.items():
        with pytest.raises(CheckpointError) as info:
            read_state_dict(tmp_path / name)
        message = str(info.value)
        assert name in message and needle in message and "\n" not in message, message
        assert "weights_only" not in message and "torch.load" not in message, message
    for name in ("cut.pth", "pickled.pth"):  # and on the command line: one line of our own
        proc = las2_cli(
            "predict", str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", str(tmp_path / "out"),
            "--weights", str(tmp_path / name), "--device", "cpu",
        )  # fmt: skip
        assert_one_error_line(proc, name, cases[name])
        assert "weights_only" not in proc.stderr
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ 13: warnings are las2 lines
def test_random_initialisation_warning_is_a_las2_line(pair_dir: Path, tmp_path: Path) -> None:
    if default_weights("las2-m") is not None:
        pytest.skip("trained LAS2-M weights ship with this build")
    proc = las2_cli(
        "predict", str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", str(tmp_path), "--model",
        "las2-m", "--device", "cpu", "--save", "npy",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    warning = [line for line in proc.stderr.splitlines() if "no trained weights" in line]
    assert warning and warning[0].startswith("las2: warning: no trained weights ship with las2 for las2-m")
    assert "UserWarning" not in proc.stderr and ".py:" not in proc.stderr
