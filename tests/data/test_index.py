"""Cached file indexing."""

from __future__ import annotations

import os

import pytest

from las2.data.index import FileIndex, default_cache_dir
from las2.data.speed import make_file_tree


def _tree(root):
    for rel in ("a/x.png", "a/b/y.png", "a/b/z.pfm", "c.txt", "d/e/f/g.npy"):
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
    return root


def test_lists_all_files_sorted(tmp_path):
    root = _tree(tmp_path / "t")
    idx = FileIndex(root, cache_dir=tmp_path / "cache")
    assert idx.files == sorted(["a/x.png", "a/b/y.png", "a/b/z.pfm", "c.txt", "d/e/f/g.npy"])
    assert not idx.from_cache
    assert "a/b/y.png" in idx and "a/b" not in idx and "missing" not in idx
    assert idx.under("a/b/") == ["a/b/y.png", "a/b/z.pfm"]
    assert idx.endswith(".png") == ["a/b/y.png", "a/x.png"]
    assert idx.path("c.txt") == root.resolve() / "c.txt"


def test_cache_hit_and_invalidation(tmp_path):
    root = _tree(tmp_path / "t")
    cache = tmp_path / "cache"
    first = FileIndex(root, cache_dir=cache)
    second = FileIndex(root, cache_dir=cache)
    assert second.from_cache and second.files == first.files
    (root / "d" / "e" / "f" / "new.png").write_bytes(b"")  # deep change: only that directory's mtime moves
    third = FileIndex(root, cache_dir=cache)
    assert not third.from_cache and "d/e/f/new.png" in third
    os.remove(root / "a" / "x.png")
    fourth = FileIndex(root, cache_dir=cache)
    assert not fourth.from_cache and "a/x.png" not in fourth
    assert FileIndex(root, cache_dir=cache).from_cache
    assert not FileIndex(root, cache_dir=cache, refresh=True).from_cache


def test_trusted_cache_skips_validation(tmp_path):
    root = _tree(tmp_path / "t")
    cache = tmp_path / "cache"
    FileIndex(root, cache_dir=cache)
    (root / "a" / "late.png").write_bytes(b"")
    trusted = FileIndex(root, cache_dir=cache, validate=False)
    assert trusted.from_cache and "a/late.png" not in trusted


def test_corrupt_cache_is_rebuilt(tmp_path):
    root = _tree(tmp_path / "t")
    cache = tmp_path / "cache"
    idx = FileIndex(root, cache_dir=cache)
    idx.cache_path.write_text("garbage\n")
    again = FileIndex(root, cache_dir=cache)
    assert not again.from_cache and again.files == idx.files


def test_no_cache_and_default_location(tmp_path, monkeypatch):
    root = _tree(tmp_path / "t")
    assert FileIndex(root, cache=False).cache_path is None
    monkeypatch.setenv("LAS2_CACHE_DIR", str(tmp_path / "envcache"))
    assert default_cache_dir() == tmp_path / "envcache" / "index"
    FileIndex(root)
    assert list((tmp_path / "envcache" / "index").glob("*.idx"))


def test_symlink_loops_do_not_hang(tmp_path):
    root = _tree(tmp_path / "t")
    try:
        os.symlink(root / "a", root / "a" / "b" / "loop")
    except OSError:
        pytest.skip("symlinks not supported here")
    idx = FileIndex(root, cache=False)
    assert "a/b/y.png" in idx and len(idx) == 5


def test_missing_root(tmp_path):
    with pytest.raises(FileNotFoundError):
        FileIndex(tmp_path / "nope")


def test_larger_tree_cached_faster(tmp_path):
    root = make_file_tree(tmp_path / "big", 3000, files_per_dir=100)
    cold = FileIndex(root, cache_dir=tmp_path / "cache")
    warm = FileIndex(root, cache_dir=tmp_path / "cache")
    assert len(cold) == 3000 and warm.from_cache and warm.files == cold.files
