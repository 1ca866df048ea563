"""las2/_package.py: the version and the lazy exports of ``import las2``."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

import las2
from las2._package import __version__, lazy_getattr

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_is_the_one_of_pyproject() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert __version__ == las2.__version__ == project["version"]


def test_lazy_exports_resolve_on_access_and_refuse_unknown_names() -> None:
    getter = lazy_getattr("pkg", {"sep": "os"})
    assert getter("sep") == __import__("os").sep
    with pytest.raises(AttributeError, match="module 'pkg' has no attribute 'nope'"):
        getter("nope")
