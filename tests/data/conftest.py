"""Fixtures of the data tests: every test gets its own index-cache folder (nothing is written to ~/.cache)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _index_cache_in_tmp(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LAS2_CACHE_DIR", str(tmp_path_factory.mktemp("las2-cache")))
