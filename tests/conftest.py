"""Shared pytest fixtures."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _las2_cache_in_tmp(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test (and the commands it runs) gets an empty las2 cache: a graph cached by ``las2 export --cache``
    on this machine would otherwise change which runtime ``las2 predict`` uses."""
    monkeypatch.setenv("LAS2_CACHE_DIR", str(tmp_path_factory.mktemp("las2-cache")))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only ``shared`` folder beside the repository (real samples, docs, reference vectors)."""
    path = REPO_ROOT.parent / "shared"
    if not path.is_dir():
        pytest.skip(f"shared material not found at {path} (expected a 'shared' folder beside the repo)")
    return path


@pytest.fixture(scope="session")
def motorcycle(shared_dir: Path) -> Path:
    """The MiddEval3 quarter-resolution Motorcycle folder (im0.png, im1.png, disp0GT.pfm, calib.txt, …)."""
    path = shared_dir / "data" / "MiddEval3" / "trainingQ" / "Motorcycle"
    if not (path / "im0.png").is_file():
        pytest.skip(f"MiddEval3 Motorcycle sample missing under {path}")
    return path


@pytest.fixture(scope="session")
def benchmark_script() -> Callable[[str], ModuleType]:
    """Loader of a script under ``benchmarks/`` as a module (they are scripts, not a package):
    ``benchmark_script("gpu_check")`` imports ``benchmarks/gpu_check.py``."""

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
