"""The training presets ship inside the package: ``las2:NAME`` works from a wheel, without a source checkout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from train_helpers import CONFIGS, REPO

from las2.errors import InputError
from las2.train.config import config_name, list_presets, load_config, preset_dir, resolve_config


def test_presets_live_in_the_package():
    assert preset_dir() == CONFIGS
    names = list_presets()
    for stage in (1, 2, 3):
        for variant in "smlh":
            assert f"stage{stage}-{variant}" in names
    assert {"cpu-smoke", "cpu-tiny-stage1", "default-s-stage1"} <= set(names)
    assert not [n for n in names if n.startswith("_")]  # bases are not listed
    assert not (REPO / "configs").exists()  # one copy only


@pytest.mark.parametrize("name", ["stage1-m", "stage3-h", "cpu-smoke"])
def test_preset_name_equals_the_file(name):
    assert load_config(f"las2:{name}") == load_config(CONFIGS / f"{name}.yaml")
    assert load_config(f"las2:{name}.yaml") == load_config(f"las2:{name}")
    assert config_name(f"las2:{name}") == name and config_name(CONFIGS / f"{name}.yaml") == name


def test_unknown_preset_lists_the_available_ones():
    with pytest.raises(InputError, match=r"unknown preset 'las2:stage9-s'; available: .*stage1-m"):
        resolve_config("las2:stage9-s")
    with pytest.raises(InputError, match="unknown preset"):
        resolve_config("las2:../pyproject")


def test_user_config_inherits_a_packaged_preset(tmp_path):
    (tmp_path / "mine.yaml").write_text("base: las2:cpu-smoke\nsteps: 7\noptim: {lr: 1.0e-3}\n")
    cfg, ref = load_config(tmp_path / "mine.yaml"), load_config("las2:cpu-smoke")
    assert cfg.steps == 7 and cfg.optim.lr == pytest.approx(1e-3)
    assert cfg.model == ref.model and cfg.data == ref.data and cfg.batch == ref.batch


def test_train_command_takes_a_preset_name(tmp_path):
    from train_helpers import run_cli

    proc = run_cli("train", "las2:stage1-s", "batch.per_device=4", "--print-config")
    assert proc.returncode == 0, proc.stderr
    assert "name: las2-s" in proc.stdout and "per_device: 4" in proc.stdout
    proc = run_cli("train", "las2:nope", "--out", tmp_path / "run")
    assert proc.returncode == 2 and proc.stderr.startswith("las2: error: unknown preset 'las2:nope'")
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_wheel_contains_the_presets(tmp_path):
    """Build the wheel from the project's files and load a preset from the unpacked wheel alone."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (REPO / name).exists():
            shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "las2", src / "las2", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp_path / "dist"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            dist,
            src,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"},
    )
    if proc.returncode != 0 and "No module named" in proc.stderr:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (wheel,) = dist.glob("las2-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "site")
    assert any(n.startswith("las2-0") and n.endswith("/LICENSE") for n in names)  # the licence ships too
    for preset in ("stage1-s.yaml", "_stage1.yaml", "_recipe.yaml", "cpu-smoke.yaml", "default-s-stage3.yaml"):
        assert f"las2/configs/{preset}" in names
    code = (
        "import las2; from las2.train.config import load_config; print(las2.__file__); "
        "print(load_config('las2:stage1-s').model.name)"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    where, model = out.stdout.split()
    assert Path(where).is_relative_to(tmp_path / "site") and model == "las2-s"
