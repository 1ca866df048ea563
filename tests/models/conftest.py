"""Fixtures for the model tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

Manifest = dict[str, tuple[tuple[int, ...], str]]


def _read(path: Path) -> Manifest:
    rows = {}
    for line in path.read_text().splitlines()[1:]:
        key, shape, dtype = line.split("\t")
        dims = () if shape == "scalar" else tuple(int(s) for s in shape.split("x"))
        rows[key] = (dims, dtype)
    return rows


@pytest.fixture(scope="session")
def read_key_manifest() -> Callable[[Path], Manifest]:
    """Reader of the official ``keys_{s,m,l,h}.tsv`` manifests: key → (shape, dtype)."""
    return _read
