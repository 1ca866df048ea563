"""Open a benchmark's training split (with ground truth) under the name ``las2 eval --dataset`` uses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from las2.errors import InputError
from las2.eval.protocol import PROTOCOLS


def load_benchmark(name: str, root: str | Path, **kwargs: Any) -> Any:
    """The dataset (sized, indexable, yielding sample dicts) of benchmark ``name`` under ``root``.

    Benchmark names are those of :data:`las2.eval.protocol.PROTOCOLS`, which are also dataset names of
    :func:`las2.data.datasets.build_dataset` (training split, ground truth included). A root that does
    not hold the benchmark raises :class:`las2.errors.DatasetError` showing the expected layout; pairs
    with a missing file are left out by the dataset (it logs how many), pairs without ground truth are
    kept and counted by the evaluation.
    """
    if name not in PROTOCOLS:
        raise InputError(f"unknown benchmark {name!r}; choose one of: {', '.join(PROTOCOLS)}")
    from las2.data.datasets import build_dataset

    return build_dataset(name, Path(root), **kwargs)
