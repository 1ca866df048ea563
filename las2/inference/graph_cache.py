"""A cached ONNX graph of the shipped model: the quick start of ``las2 predict`` on the CPU.

Most of the time ``las2 predict`` takes for one pair is ``import torch``. ``las2 export --cache`` exports the
model whose weights ship with las2 once (a dynamic graph, checked against PyTorch like every export) into
``<cache>/graphs/``; from then on ``las2 predict`` with the default model, weights and options runs that graph
through onnxruntime and never imports torch (``--runtime torch`` runs PyTorch as before). The graph gives the
PyTorch disparities within the export check's tolerance (1e-3 px).

The cache is keyed by the shipped weights: ``graphs/default.json`` records the model, the weights file under
``las2/assets/``, the SHA-256 of its bytes and the las2 version. A release with other weights, or another
las2 version, makes the entry stale, and ``las2 predict`` runs PyTorch until ``las2 export --cache`` is run again.

Cache location: ``$LAS2_CACHE_DIR``, else ``$XDG_CACHE_HOME/las2``, else ``~/.cache/las2``. This module imports
neither torch nor the models.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

ASSETS = Path(__file__).resolve().parent.parent / "assets"
"""The folder of the weights that ship inside the package (the models' ``shipped_file``)."""

ENTRY = "default.json"


def cache_root() -> Path:
    """las2's cache folder (module docstring): the graphs live in its ``graphs/``, the file indexes in ``index/``."""
    env = os.environ.get("LAS2_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "las2"


def weights_digest(path: str | Path) -> str:
    """The first 16 hex digits of the SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class CachedGraph:
    """One cache entry: ``model`` (e.g. ``las2-s``), ``weights_file`` (under ``las2/assets/``), its
    ``weights_sha256`` (16 hex digits), the ``las2_version`` that exported it and ``graph`` (file name in
    ``graphs/``)."""

    model: str
    weights_file: str
    weights_sha256: str
    las2_version: str
    graph: str

    def path(self, root: Path | None = None) -> Path:
        return (root or cache_root()) / "graphs" / self.graph


def _version() -> str:
    from las2._package import __version__

    return __version__


def _same_model(name: str | None, model: str) -> bool:
    return name is None or name.strip().lower().replace("_", "-") == model


def find_cached_graph(model: str | None = None, root: Path | None = None, assets: Path = ASSETS) -> Path | None:
    """The cached graph of the shipped weights, or None when there is none, when it is stale (other weights in
    ``assets``, another las2 version) or when ``model`` names another model (None: the shipped one)."""
    root = root or cache_root()
    try:
        entry = CachedGraph(**json.loads((root / "graphs" / ENTRY).read_text()))
    except (OSError, ValueError, TypeError):
        return None
    weights = assets / entry.weights_file
    graph = entry.path(root)
    if not _same_model(model, entry.model) or entry.las2_version != _version():
        return None
    if not weights.is_file() or not graph.is_file() or weights_digest(weights) != entry.weights_sha256:
        return None
    return graph


def store_cached_graph(model: str, weights: Path, write: Callable[[Path], None], root: Path | None = None) -> Path:
    """Write the graph of ``model`` with the shipped ``weights`` into the cache and make it the entry;
    ``write(path)`` writes the checked graph to ``path`` (a temporary file, renamed into place only when
    ``write`` returns). Returns the graph's path."""
    from las2.atomic import atomic_write

    root = root or cache_root()
    digest = weights_digest(weights)
    entry = CachedGraph(model, weights.name, digest, _version(), f"{model}-{digest}.onnx")
    graph = entry.path(root)
    graph.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(graph) as tmp:
        write(tmp)
    with atomic_write(root / "graphs" / ENTRY) as tmp:
        tmp.write_text(json.dumps(asdict(entry), indent=2) + "\n")
    return graph


def gpu_possible() -> bool:
    """Whether ``--device auto`` could pick a GPU, told without importing torch: a macOS machine (MPS) or an
    NVIDIA driver."""
    return sys.platform == "darwin" or Path("/proc/driver/nvidia/version").exists()


def quick_start_graph(
    name: str | None,
    weights: str | None,
    device: str | None,
    *,
    optimize: bool | None = None,
    precision: str = "fp32",
    compile: bool = False,
    iters: int | None = None,
) -> Path | None:
    """The cached graph ``las2 predict --runtime auto`` runs instead of PyTorch for these options, or None.

    Only the shipped model with its shipped weights (``weights="default"``), on the CPU (``--device cpu``, or
    ``auto`` where no GPU can be picked), in fp32, with the fast path (``optimize`` not False), uncompiled and
    at the default iterations, and only when onnxruntime is installed and the cache entry is current.
    """
    if weights != "default" or precision != "fp32" or compile or optimize is False or iters is not None:
        return None
    if device not in (None, "auto", "cpu") or (device != "cpu" and gpu_possible()):
        return None
    if importlib.util.find_spec("onnxruntime") is None:
        return None
    return find_cached_graph(name)
