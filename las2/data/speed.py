"""Speed and correctness measurements of the data pipeline (plain functions; ``benchmarks/data_bench.py``
runs them all and prints the numbers).

* :func:`warp_error` — mean |left − right warped by the GT| over a mask (the synthetic generator's proof);
* :func:`bench_synthetic` — procedural pairs per second in this process (one core);
* :func:`bench_index` — :class:`~las2.data.index.FileIndex` on a fabricated tree of empty files: cold (full
  walk, no index cache) and cached (load + directory validation) times;
* :func:`bench_loader` — samples per second through ``torch.utils.data.DataLoader`` with 0, 1, 2 workers.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["warp_error", "bench_synthetic", "bench_index", "bench_loader", "make_file_tree"]


def warp_error(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, mask: np.ndarray) -> float:
    """Mean absolute grey-level difference between ``left`` and ``right`` sampled at ``x − d`` (linear
    interpolation along the row), over ``mask`` pixels whose match lies inside the right image.

    Args:
        left, right: uint8 H×W×3; disparity: float H×W px (left view); mask: bool H×W.
    """
    lf, rt = left.astype(np.float64), right.astype(np.float64)
    h, w = disparity.shape
    xr = np.arange(w)[None, :] - disparity.astype(np.float64)
    inside = mask & (xr >= 0) & (xr <= w - 1)
    x0 = np.clip(np.floor(xr).astype(np.int64), 0, w - 1)
    x1 = np.clip(x0 + 1, 0, w - 1)
    f = (xr - x0)[:, :, None]
    rows = np.arange(h)[:, None]
    warped = rt[rows, x0] * (1 - f) + rt[rows, x1] * f
    err = np.abs(warped - lf).mean(axis=2)
    return float(err[inside].mean())


def bench_synthetic(num: int = 10, height: int = 384, width: int = 768, seed: int = 0) -> dict[str, float]:
    """Render ``num`` pairs (after one warm-up render) in this process; report pairs per wall-clock second and per
    CPU second (numpy runs these renders on one core), and the warp-proof MAE over the non-occluded pixels."""
    from las2.data.synthetic import render_pair, sample_seed

    render_pair(sample_seed(seed, 10_000), height, width)  # warm-up: texture bank, photos
    maes = []
    t0, c0 = time.perf_counter(), time.process_time()
    samples = [render_pair(sample_seed(seed, i), height, width) for i in range(num)]
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    for s in samples:
        maes.append(warp_error(s["left"], s["right"], s["disparity"], s["nonocc"]))
    return {
        "pairs_per_s": num / dt,
        "seconds_per_pair": dt / num,
        "pairs_per_cpu_s": num / cpu,  # this process's CPU time: one core's throughput, robust to contention
        "warp_mae_mean": float(np.mean(maes)),
        "warp_mae_max": float(np.max(maes)),
        "nonocc_fraction": float(np.mean([s["nonocc"].mean() for s in samples])),
        "disparity_max": float(max(s["disparity"].max() for s in samples)),
        "disparity_min": float(min(s["disparity"].min() for s in samples)),
    }


def make_file_tree(root: str | os.PathLike, num_files: int, files_per_dir: int = 500, depth: int = 2) -> Path:
    """Create ``num_files`` empty ``.png`` files in a tree ``d00/d00/...`` of ``files_per_dir`` files each."""
    root = Path(root)
    n_dirs = -(-num_files // files_per_dir)
    fan = max(2, int(np.ceil(n_dirs ** (1 / depth))))
    made = 0
    for k in range(n_dirs):
        parts, rest = [], k
        for _ in range(depth):
            parts.append(f"d{rest % fan:03d}")
            rest //= fan
        d = root.joinpath(*parts)
        d.mkdir(parents=True, exist_ok=True)
        for j in range(min(files_per_dir, num_files - made)):
            (d / f"{j:06d}.png").touch()
        made += min(files_per_dir, num_files - made)
    return root


def bench_index(num_files: int = 100_000, files_per_dir: int = 500, workdir: str | None = None) -> dict[str, Any]:
    """Index a fabricated tree of ``num_files`` empty files: cold (walk) and cached (load + validate)."""
    from las2.data.index import FileIndex

    tmp = Path(tempfile.mkdtemp(prefix="las2-index-bench-", dir=workdir))
    try:
        t0 = time.perf_counter()
        tree = make_file_tree(tmp / "tree", num_files, files_per_dir)
        create_s = time.perf_counter() - t0
        cache = tmp / "cache"
        cold = FileIndex(tree, cache_dir=cache, refresh=True)
        cached = FileIndex(tree, cache_dir=cache)
        trusted = FileIndex(tree, cache_dir=cache, validate=False)
        assert cached.from_cache and trusted.from_cache and cached.files == cold.files
        (tree / "d000" / "d000" / "new.png").touch()  # a change must invalidate the cache
        changed = FileIndex(tree, cache_dir=cache)
        t0 = time.perf_counter()
        globbed = sum(1 for p in tree.rglob("*") if p.is_file())
        glob_s = time.perf_counter() - t0
        return {
            "files": len(cold),
            "dirs_created_in_s": create_s,
            "cold_walk_s": cold.seconds,
            "cached_validated_s": cached.seconds,
            "cached_trusted_s": trusted.seconds,
            "rebuilt_after_change": not changed.from_cache and len(changed) == len(cold) + 1,
            "pathlib_rglob_s": glob_s,
            "pathlib_rglob_files": globbed,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_loader(
    dataset: Any, workers: Sequence[int] = (0, 1, 2), num_samples: int = 16, batch_size: int = 2
) -> dict[int, float]:
    """Samples per second through a ``DataLoader`` (with :func:`collate_stereo`) for each worker count.

    Worker start-up is excluded: timing starts after the first batch arrives.
    """
    import torch
    from torch.utils.data import DataLoader

    from las2.data.collate import collate_stereo

    total = num_samples + batch_size  # the first batch is a warm-up
    if len(dataset) < total:
        raise ValueError(f"bench_loader needs a dataset of at least {total} samples, got {len(dataset)}")
    subset = torch.utils.data.Subset(dataset, list(range(total)))
    out: dict[int, float] = {}
    for nw in workers:
        loader = DataLoader(subset, batch_size=batch_size, num_workers=nw, collate_fn=collate_stereo)
        it = iter(loader)
        next(it)  # worker start-up and caches
        t0 = time.perf_counter()
        seen = sum(batch["left"].shape[0] for batch in it)
        out[nw] = seen / (time.perf_counter() - t0)
        del it, loader
    return out
