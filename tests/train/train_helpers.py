"""Helpers shared by the training tests: paths, tiny-run overrides, a CLI runner, metrics readers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "las2" / "configs"

# Runs `las2 train` / `las2 pseudo-label` through the command modules (the same code path as the CLI).
CLI = (
    "import argparse, importlib, sys\n"
    "from las2.errors import Las2Error\n"
    "mod = importlib.import_module('las2.commands.' + sys.argv[1])\n"
    "p = argparse.ArgumentParser(prog='las2 ' + mod.NAME); mod.add_arguments(p)\n"
    "try:\n"
    "    sys.exit(mod.run(p.parse_args(sys.argv[2:])))\n"
    "except Las2Error as e:\n"
    "    print(f'las2: error: {e}', file=sys.stderr); sys.exit(2)\n"
)


def cli_command(command: str, *args: str) -> list[str]:
    return [sys.executable, "-c", CLI, command, *map(str, args)]


def run_cli(command: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        cli_command(command, *args), cwd=REPO, capture_output=True, text=True, timeout=timeout, env=env
    )


def read_metrics(run_dir: Path) -> list[dict]:
    path = Path(run_dir) / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def losses(run_dir: Path) -> dict[int, float]:
    return {r["step"]: r["loss"] for r in read_metrics(run_dir) if "loss" in r}


# Quiet settings for the short runs (on top of the las2:cpu-tiny-* presets).
TINY = ["log.tensorboard=false", "log.progress=false"]
