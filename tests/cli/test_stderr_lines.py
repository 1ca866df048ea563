"""Every line a command writes on stderr is las2's own (``las2: …`` or ``las2 <command>: …``): torch's and PIL's
warnings become one ``las2: warning:`` line or nothing, and the CLI's wording speaks the CLI's options."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from las2.commands.common import usable_cores

LAS2_LINE = re.compile(r"^las2( [a-z-]+)?: ")


def las2_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "las2.cli", *args], capture_output=True, text=True, env=env, timeout=600
    )


def assert_las2_lines(proc: subprocess.CompletedProcess) -> list[str]:
    """Every stderr line starts with ``las2:`` or ``las2 <command>:``; returns the lines."""
    lines = proc.stderr.splitlines()
    strays = [line for line in lines if not LAS2_LINE.match(line)]
    assert not strays, proc.stderr
    return lines


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> tuple[str, str]:
    folder = tmp_path_factory.mktemp("pair")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (128, 192, 3), dtype=np.uint8)
    Image.fromarray(img).save(folder / "left.png")
    Image.fromarray(np.roll(img, -3, axis=1)).save(folder / "right.png")
    return str(folder / "left.png"), str(folder / "right.png")


def _blank_png(path: Path, width: int, height: int) -> str:
    Image.new("L", (width, height)).save(path, compress_level=1)
    return str(path)


def test_pickled_checkpoint_is_our_refusal_alone(pair, tmp_path: Path) -> None:
    # protocol 5: torch.load adds a 2-line UserWarning about pickle protocols before refusing the objects
    weights = tmp_path / "pickled.pth"
    torch.save({"model": {"w": torch.zeros(2)}, "args": argparse.Namespace(lr=1)}, weights, pickle_protocol=5)
    proc = las2_cli("predict", *pair, "-o", str(tmp_path / "out"), "--weights", str(weights), "--device", "cpu")
    (line,) = assert_las2_lines(proc)
    assert proc.returncode == 2 and line.startswith("las2: error: ") and "pickled Python objects" in line


def test_a_very_large_pair_says_size_memory_and_scale_before_anything_runs(tmp_path: Path) -> None:
    big = _blank_png(tmp_path / "big.png", 9500, 9500)  # 90 Mpx: above PIL's warning threshold and las2's bound
    (tmp_path / "taken").write_text("x")  # -o is a file: the command stops after the warning, before any model
    proc = las2_cli("predict", big, big, "-o", str(tmp_path / "taken"))
    lines = assert_las2_lines(proc)
    assert proc.returncode == 2 and "DecompressionBomb" not in proc.stderr
    (warning,) = [line for line in lines if line.startswith("las2: warning: ")]
    assert "9500×9500 px (90 Mpx)" in warning and " GB of memory" in warning and "--scale 0.66" in warning
    assert lines[-1].startswith("las2: error: ")


def test_a_pair_above_what_pil_decodes_is_one_error_line(tmp_path: Path) -> None:
    huge = _blank_png(tmp_path / "huge.png", 13500, 13500)  # 182 Mpx: PIL refuses to decode it
    proc = las2_cli("predict", huge, huge, "-o", str(tmp_path / "out"))
    (line,) = assert_las2_lines(proc)
    assert proc.returncode == 2 and line.startswith("las2: error: ") and "179 Mpx" in line and "huge.png" in line


def test_warnings_of_a_prediction_speak_the_cli(pair, tmp_path: Path) -> None:
    cores = usable_cores()
    proc = las2_cli(
        "predict", *pair, "-o", str(tmp_path), "--model", "las2-m", "--threads", str(cores + 1), "--max-disp",
        "400", "--save", "npy", "--device", "cpu",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = assert_las2_lines(proc)
    threads = [line for line in lines if "--threads" in line]
    assert len(threads) == 1 and f"--threads {cores + 1} " in threads[0] and f" {cores} CPU core" in threads[0]
    (weights,) = [line for line in lines if line.startswith("las2: warning: no trained weights")]
    assert "--weights FILE" in weights
    (scale,) = [line for line in lines if "--max-disp 400 px" in line]
    assert "scale 0.48" in scale


def test_folders_end_with_the_pair_rate(pair, tmp_path: Path) -> None:
    left_dir, right_dir = tmp_path / "l", tmp_path / "r"
    for folder, source in ((left_dir, pair[0]), (right_dir, pair[1])):
        folder.mkdir()
        for name in ("a.png", "b.png"):
            (folder / name).write_bytes(Path(source).read_bytes())
    proc = las2_cli("predict", str(left_dir), str(right_dir), "-o", str(tmp_path / "out"), "--weights", "random")
    assert proc.returncode == 0, proc.stderr
    lines = assert_las2_lines(proc)
    assert any(re.match(r"las2 predict: 2 pairs in [\d.]+ s, [\d.]+ pairs/s", line) for line in lines), lines


def test_eval_on_own_pairs(tmp_path: Path) -> None:
    from las2.data.readers import write_fake_dataset

    write_fake_dataset("folder", tmp_path / "pairs", num_samples=1, height=64, width=128)
    proc = las2_cli(
        "eval", "--dataset", "folder", "--root", str(tmp_path / "pairs"), "--model", "las2-s", "--weights",
        "random", "--device", "cpu", "--save-dir", str(tmp_path / "eval"), "--no-progress",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert_las2_lines(proc)
    assert "on your own pairs" in proc.stdout and "Your own" not in proc.stdout


def test_export_and_bench_lines(tmp_path: Path) -> None:
    proc = las2_cli(
        "export", "--model", "las2-s", "--weights", "random", "--height", "64", "--width", "256", "-o",
        str(tmp_path / "s.onnx"),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert_las2_lines(proc)
    cores = usable_cores()
    proc = las2_cli(
        "bench", "--model", "las2-s", "--size", "64x128", "--device", "cpu", "--threads", str(cores + 1),
        "--warmup", "0", "--runs", "1", "--no-isolate",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (line,) = assert_las2_lines(proc)
    assert line.startswith("las2: warning: ") and f"--threads {cores + 1} " in line


def test_a_library_warning_is_one_las2_line(capsys) -> None:
    """The display hook itself: a torch-style two-line warning from a library becomes its first line, once."""
    from las2.cli import _las2_warnings

    show = _las2_warnings()
    path = os.path.join(os.path.dirname(torch.__file__), "serialization.py")
    for _ in range(2):
        show(UserWarning("Detected pickle protocol 5.\n  result = unpickler.load()"), UserWarning, path, 1)
    show(UserWarning("x"), UserWarning, "/elsewhere/tool.py", 3)
    for category in (DeprecationWarning, FutureWarning, PendingDeprecationWarning):  # the library's own API
        show(category("`torch.jit.script_method` is deprecated"), category, path, 2)
    assert capsys.readouterr().err.splitlines() == [
        "las2: warning: torch: Detected pickle protocol 5.",
        "las2: warning: python: x",
    ]
