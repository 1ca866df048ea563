"""Training checkpoints: atomic writes, ``weights_only`` loading, RNG states as tensors.

A checkpoint is a ``torch.save`` of plain containers and tensors (loadable with ``weights_only=True``):

``format`` ("las2-train"), ``version``, ``step`` (optimiser steps done), ``model`` (state dict),
``optimizer``, ``scheduler`` (:class:`OneCycleSchedule` fields), ``data`` (``epoch``, ``offset``: samples of
the epoch already consumed per process, ``world_size``), ``rng`` (one entry per process: torch, CUDA, numpy and
Python states as tensors), ``teacher`` (stage-2 EMA / copy teacher state dict or None), ``ema`` (the
student's weight average when ``ema.decay`` > 0, else None), ``scaler`` (fp16 AMP), ``config`` (the resolved
YAML text).

Files in the run folder: ``last.pt`` (the newest), ``step-00001000.pt`` (periodic, the newest ``keep``
kept), ``last.safetensors`` (model weights only, for ``las2.create_model(name, weights=...)``) and, with a
weight average, ``ema.safetensors`` (its weights).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from las2.atomic import atomic_write
from las2.errors import CheckpointError

FORMAT = "las2-train"
VERSION = 1
LAST = "last.pt"
LAST_WEIGHTS = "last.safetensors"
EMA_WEIGHTS = "ema.safetensors"


def save_atomic(obj: Any, path: str | Path) -> None:
    """``torch.save(obj, path)`` through a temporary file and ``os.replace``: a reader never sees half a file."""
    with atomic_write(path, durable=True) as tmp:
        torch.save(obj, tmp)


def save_weights_atomic(state: dict[str, torch.Tensor], path: str | Path, metadata: dict[str, str]) -> None:
    """Model weights as ``.safetensors`` (contiguous CPU copies), written atomically."""
    from safetensors.torch import save

    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state.items()}
    blob = save(tensors, metadata=metadata)
    with atomic_write(path, durable=True) as tmp:
        tmp.write_bytes(blob)


def link_or_copy(src: str | Path, dst: str | Path) -> None:
    """Make ``dst`` a hard link to ``src`` (no second write of a large file), or an atomic copy."""
    import shutil

    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(f".{dst.name}.link")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a training checkpoint with ``weights_only=True``; raises :class:`CheckpointError` when unusable."""
    from las2.models.weights import load_checkpoint_file

    path = Path(path)
    ckpt = load_checkpoint_file(path)
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a las2 training checkpoint")
    if int(ckpt.get("version", 0)) > VERSION:
        raise CheckpointError(f"{path} has checkpoint version {ckpt['version']}; this las2 reads ≤ {VERSION}")
    return ckpt


def find_last(out_dir: str | Path) -> Path | None:
    """``out_dir/last.pt`` when it exists."""
    path = Path(out_dir) / LAST
    return path if path.is_file() else None


def prune_periodic(out_dir: str | Path, keep: int) -> None:
    """Delete all but the newest ``keep`` ``step-*.pt`` files."""
    files = sorted(Path(out_dir).glob("step-*.pt"))
    for old in files[: max(len(files) - keep, 0)]:
        old.unlink(missing_ok=True)


def capture_rng() -> dict[str, Any]:
    """This process's RNG states (torch CPU, CUDA, numpy global, Python ``random``) as tensors and ints."""
    np_state = np.random.get_state()
    py_version, py_state, py_gauss = random.getstate()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy_keys": torch.from_numpy(np_state[1].astype(np.int64)),
        "numpy_pos": int(np_state[2]),
        "numpy_gauss": [int(np_state[3]), float(np_state[4])],
        "python_version": int(py_version),
        "python_state": torch.tensor(py_state, dtype=torch.int64),
        "python_gauss": None if py_gauss is None else float(py_gauss),
    }
    if torch.cuda.is_available():
        state["cuda"] = [s for s in torch.cuda.get_rng_state_all()]
    return state


def restore_rng(state: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng`."""
    torch.set_rng_state(state["torch"])
    keys = state["numpy_keys"].numpy().astype(np.uint32)
    has_gauss, cached = state["numpy_gauss"]
    np.random.set_state(("MT19937", keys, int(state["numpy_pos"]), int(has_gauss), float(cached)))
    py_state = tuple(int(v) for v in state["python_state"].tolist())
    random.setstate((int(state["python_version"]), py_state, state["python_gauss"]))
    if "cuda" in state and torch.cuda.is_available() and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])


def read_model_state(path: str | Path, ema: bool = False) -> dict[str, torch.Tensor]:
    """Model weights from a ``las2 train`` checkpoint, a ``.safetensors`` file or a ``.pth`` state dict.

    ``ema``: the weight average stored in a ``las2 train`` checkpoint instead of its model (CheckpointError
    when it holds none, or when ``path`` is not such a checkpoint)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"weights file not found: {path}")
    from las2.models.weights import load_checkpoint_file

    obj = load_checkpoint_file(path, what="weights")
    is_train_checkpoint = isinstance(obj, dict) and obj.get("format") == FORMAT
    if ema:
        if not is_train_checkpoint or obj.get("ema") is None:
            raise CheckpointError(f"{path} holds no weight average (train with ema.decay > 0)")
        return obj["ema"]
    if is_train_checkpoint:
        return obj["model"]
    for key in ("model", "state_dict"):
        if isinstance(obj, dict) and isinstance(obj.get(key), dict):
            obj = obj[key]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{path} holds no state dict")
    if obj and all(k.startswith("module.") for k in obj):
        obj = {k[len("module.") :]: v for k, v in obj.items()}
    return obj
