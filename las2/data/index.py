"""Fast, cached listing of the files under a dataset root.

Indexing a dataset with a million files by globbing on every start is slow (minutes on network disks). A
:class:`FileIndex` walks the tree once with ``os.scandir`` and stores the sorted list of relative file paths,
together with the modification time of every directory, in a cache file. Later runs read the cache and only
``stat`` the directories (adding, removing or renaming a file changes its directory's mtime), so a cached
index of a large tree loads in a fraction of the cold time; any change in the tree triggers a re-walk.

Cache location: ``cache_dir`` argument, else ``$LAS2_CACHE_DIR/index``, else ``$XDG_CACHE_HOME/las2/index``,
else ``~/.cache/las2/index``. The cache file name is a hash of the resolved root path. Pass ``cache=False`` to
disable caching.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from bisect import bisect_left
from collections.abc import Iterator
from pathlib import Path

from las2.atomic import atomic_write

__all__ = ["FileIndex", "default_cache_dir"]

_VERSION = 1


def default_cache_dir() -> Path:
    """Directory for index caches (see module docstring)."""
    from las2.inference.graph_cache import cache_root

    return cache_root() / "index"


def _walk(root: str) -> tuple[list[tuple[str, int]], list[str]]:
    """Walk ``root`` (following directory symlinks, without loops).

    Returns ``(dirs, files)``: ``dirs`` as (relative dir, mtime_ns) with ``""`` for the root, ``files`` as
    relative POSIX paths (unsorted).
    """
    dirs: list[tuple[str, int]] = []
    files: list[str] = []
    seen: set[tuple[int, int]] = set()
    st = os.stat(root)
    seen.add((st.st_dev, st.st_ino))
    dirs.append(("", st.st_mtime_ns))
    stack = [("", root)]
    while stack:
        rel, absdir = stack.pop()
        prefix = rel + "/" if rel else ""
        try:
            it = os.scandir(absdir)
        except OSError:
            continue
        with it:
            for entry in it:
                name = entry.name
                try:
                    if entry.is_dir(follow_symlinks=True):
                        est = entry.stat(follow_symlinks=True)
                        key = (est.st_dev, est.st_ino)
                        if key in seen:
                            continue
                        seen.add(key)
                        sub = prefix + name
                        dirs.append((sub, est.st_mtime_ns))
                        stack.append((sub, entry.path))
                    elif entry.is_file(follow_symlinks=True):
                        files.append(prefix + name)
                except OSError:
                    continue
    return dirs, files


class FileIndex:
    """Sorted list of all files below ``root``, cached on disk.

    Args:
        root: dataset root directory.
        cache: use (read and write) the on-disk cache.
        cache_dir: where cache files go (default :func:`default_cache_dir`).
        refresh: ignore an existing cache and walk the tree again.
        validate: on a cache hit, ``stat`` every cached directory and re-walk if any mtime changed
            (cheap: one ``stat`` per directory, not per file). ``False`` trusts the cache blindly.

    Attributes:
        files: sorted relative POSIX paths of all regular files.
        from_cache: whether this index was loaded from the cache.
        seconds: time spent building or loading the index.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        cache: bool = True,
        cache_dir: str | os.PathLike | None = None,
        refresh: bool = False,
        validate: bool = True,
    ) -> None:
        t0 = time.perf_counter()
        self.root = Path(root).resolve()
        if not self.root.is_dir():
            raise FileNotFoundError(f"not a directory: {self.root}")
        self.cache_path: Path | None = None
        if cache:
            key = hashlib.sha1(str(self.root).encode("utf-8")).hexdigest()[:20]
            self.cache_path = Path(cache_dir if cache_dir is not None else default_cache_dir()) / f"{key}.idx"
        self.from_cache = False
        loaded = None
        if self.cache_path is not None and not refresh:
            loaded = self._load(self.cache_path, validate)
        if loaded is not None:
            self.files = loaded
            self.from_cache = True
        else:
            dirs, files = _walk(str(self.root))
            files.sort()
            self.files = files
            if self.cache_path is not None:
                self._save(self.cache_path, dirs, files)
        self._set: frozenset[str] | None = None
        self.seconds = time.perf_counter() - t0

    # -- cache file: one JSON header line, then "mtime_ns<TAB>dir" lines, then one file path per line --------

    def _save(self, path: Path, dirs: list[tuple[str, int]], files: list[str]) -> None:
        header = {"version": _VERSION, "root": str(self.root), "dirs": len(dirs), "files": len(files)}
        body = [json.dumps(header)]
        body.extend(f"{m}\t{d}" for d, m in dirs)
        body.extend(files)
        try:
            with atomic_write(path) as tmp:
                tmp.write_text("\n".join(body) + "\n", encoding="utf-8")
        except OSError:
            pass  # a read-only cache location only costs speed

    def _load(self, path: Path, validate: bool) -> list[str] | None:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return None
        lines = text.split("\n")
        if lines and lines[-1] == "":
            lines.pop()
        try:
            header = json.loads(lines[0])
            n_dirs, n_files = int(header["dirs"]), int(header["files"])
        except (ValueError, KeyError, IndexError, TypeError):
            return None
        if header.get("version") != _VERSION or header.get("root") != str(self.root):
            return None
        if len(lines) != 1 + n_dirs + n_files:
            return None
        if validate:
            root = str(self.root)
            for line in lines[1 : 1 + n_dirs]:
                mtime, _, rel = line.partition("\t")
                try:
                    if os.stat(os.path.join(root, rel) if rel else root).st_mtime_ns != int(mtime):
                        return None
                except (OSError, ValueError):
                    return None
        return lines[1 + n_dirs :]

    # -- queries --------------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[str]:
        return iter(self.files)

    def __contains__(self, rel: object) -> bool:
        if self._set is None:
            self._set = frozenset(self.files)
        return rel in self._set

    def under(self, prefix: str) -> list[str]:
        """Files whose relative path starts with ``prefix`` (e.g. ``"training/image_2/"``), sorted."""
        i = bisect_left(self.files, prefix)
        out = []
        for f in self.files[i:]:
            if not f.startswith(prefix):
                break
            out.append(f)
        return out

    def endswith(self, *suffixes: str) -> list[str]:
        """Files whose relative path ends with one of ``suffixes``, sorted."""
        return [f for f in self.files if f.endswith(suffixes)]

    def path(self, rel: str) -> Path:
        """Absolute path of a relative entry."""
        return self.root / rel
