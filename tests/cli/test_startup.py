"""What ``las2`` does before and after a command's own work: which modules the parser imports, the garbage
collector at exit, the heap of a single pair, and the --threads warning."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from las2.cli import _commands_for, main
from las2.commands.common import usable_cores, warn_threads_above_cores


def test_the_parser_loads_only_the_named_command() -> None:
    assert _commands_for(["predict", "l.png", "r.png", "-o", "out"]) == ["predict"]
    assert _commands_for(["pseudo-label", "DIR"]) == ["pseudo_label"]
    assert _commands_for(["--version"]) == []
    for argv in ([], ["-h"], ["--help", "predict"], ["no-such-command"]):
        assert _commands_for(argv) is None, argv  # every command: the full list in help and errors
    code = (
        "import sys, las2.cli as c; c.build_parser(c._commands_for(['predict', 'l', 'r'])); "
        "print(sorted(m for m in ('las2.commands.train', 'las2.commands.eval', 'tqdm', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_console_entry_freezes_the_collector_and_a_call_does_not(tmp_path: Path, capsys) -> None:
    code = (
        "import gc, sys, las2.cli; sys.argv = ['las2', 'predict', 'missing_l.png', 'missing_r.png']; "
        "rc = las2.cli.main(); print(rc, gc.get_freeze_count() > 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert proc.stdout.split() == ["2", "True"], proc.stderr
    import gc

    frozen = gc.get_freeze_count()
    assert main(["predict", str(tmp_path / "missing_l.png"), str(tmp_path / "missing_r.png")]) == 2
    assert gc.get_freeze_count() == frozen
    assert capsys.readouterr().err.startswith("las2: error: no such file")


@pytest.mark.parametrize("pairs, bounded", [(1, False), (2, True)])
def test_the_heap_is_bounded_for_folders_only(pairs: int, bounded: bool, tmp_path: Path, monkeypatch) -> None:
    import las2.commands.predict as predict

    heaps = []
    build = predict.build_matcher
    monkeypatch.setattr(predict, "build_matcher", lambda args, heap: heaps.append(heap) or build(args, heap=heap))
    rng = np.random.default_rng(0)
    for side in ("l", "r"):
        (tmp_path / side).mkdir()
        for i in range(pairs):
            Image.fromarray(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)).save(tmp_path / side / f"{i}.png")
    left, right = (str(tmp_path / "l"), str(tmp_path / "r")) if pairs > 1 else (
        str(tmp_path / "l" / "0.png"), str(tmp_path / "r" / "0.png")
    )  # fmt: skip
    argv = ["predict", left, right, "-o", str(tmp_path / "out"), "--weights", "random", "--save", "npy"]
    assert main([*argv, "--model", "las2-s", "--device", "cpu"]) == 0
    assert heaps == ["bounded" if bounded else "system"]


def test_threads_above_the_cores_warn_once() -> None:
    cores = usable_cores()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert not warn_threads_above_cores(cores)
        assert not warn_threads_above_cores(None)
        assert warn_threads_above_cores(cores + 7) and warn_threads_above_cores(cores + 7)
    (warning,) = caught
    assert f"--threads {cores + 7} " in str(warning.message) and f"the {cores} CPU core" in str(warning.message)
