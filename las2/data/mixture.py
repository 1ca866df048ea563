"""Weighted mixtures of stereo datasets, including the stage-1 synthetic mixture.

The paper trains stage 1 on seven synthetic datasets together (about 1.8 M pairs: SceneFlow, FallingThings,
FSD, CREStereo, Virtual KITTI 2, TartanAir, Dynamic Replica). :class:`StereoMixture` draws sample ``i`` from
dataset ``k`` with probability ``weights[k]`` and a uniformly random item of it, using a generator seeded by
``(seed, epoch, i)``: the mixture is reproducible and independent of the number of loader workers. With
``weights=None`` datasets are weighted by their size, i.e. every pair of the union is equally likely (the
plain concatenation of the paper's recipe); pass explicit weights to rebalance.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from las2.errors import DatasetError

__all__ = ["StereoMixture", "STAGE1_DATASETS", "build_stage1_mixture"]

log = logging.getLogger("las2.data")

#: Registry names of the stage-1 synthetic datasets.
STAGE1_DATASETS: tuple[str, ...] = (
    "sceneflow",
    "fallingthings",
    "fsd",
    "crestereo",
    "vkitti2",
    "tartanair",
    "dynamic-replica",
)


class StereoMixture:
    """Map-style dataset sampling from several datasets with given weights.

    Args:
        datasets: map-style datasets returning sample dicts.
        weights: one non-negative weight per dataset (normalised); None = proportional to ``len``.
        length: number of items per epoch; default: the total number of samples of all datasets.
        seed: seed of the sampling (and augmentation) stream.
        transform: optional ``transform(sample, rng)`` applied after loading (e.g. ``StereoAugmentation``);
            the datasets' own transforms also run, if set.
        names: optional labels stored in ``meta["source"]`` (default: each dataset's ``name`` attribute).
    """

    name = "mixture"

    def __init__(
        self,
        datasets: Sequence[Any],
        weights: Sequence[float] | None = None,
        length: int | None = None,
        seed: int = 0,
        transform: Any = None,
        names: Sequence[str] | None = None,
    ) -> None:
        if not datasets:
            raise ValueError("StereoMixture needs at least one dataset")
        sizes = np.array([len(d) for d in datasets], dtype=np.float64)
        if (sizes <= 0).any():
            raise ValueError("every dataset of a mixture must be non-empty")
        w = sizes.copy() if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != sizes.shape or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"weights must be {len(datasets)} non-negative numbers with a positive sum, got {weights}")
        self.datasets = list(datasets)
        self.weights = w / w.sum()
        self._cdf = np.cumsum(self.weights)
        self._cdf[-1] = 1.0
        self.length = int(sizes.sum()) if length is None else int(length)
        if self.length < 1:
            raise ValueError("length must be >= 1")
        self.seed = int(seed)
        self.transform = transform
        self.names = list(names) if names is not None else [getattr(d, "name", str(i)) for i, d in enumerate(datasets)]
        self.epoch = 0

    def __len__(self) -> int:
        return self.length

    def set_epoch(self, epoch: int) -> None:
        """Select the sampling stream of an epoch (also forwarded to the datasets that support it)."""
        self.epoch = int(epoch)
        for d in self.datasets:
            if hasattr(d, "set_epoch"):
                d.set_epoch(epoch)

    def locate(self, index: int) -> tuple[int, int]:
        """(dataset number, item number) that mixture item ``index`` reads in the current epoch."""
        rng = np.random.default_rng([self.seed, self.epoch, int(index), 0x313])
        k = int(np.searchsorted(self._cdf, rng.random(), side="right"))
        k = min(k, len(self.datasets) - 1)
        return k, int(rng.integers(0, len(self.datasets[k])))

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -self.length <= index < self.length:
            raise IndexError(index)
        index %= self.length
        k, j = self.locate(index)
        sample = self.datasets[k][j]
        sample["meta"] = dict(sample.get("meta") or {})
        sample["meta"]["source"] = self.names[k]
        if self.transform is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index, 0xA06])
            sample = self.transform(sample, rng)
        return sample

    def __repr__(self) -> str:
        parts = ", ".join(
            f"{n}: {len(d)} ({w:.1%})" for n, d, w in zip(self.names, self.datasets, self.weights, strict=True)
        )
        return f"StereoMixture(length={self.length}, {parts})"


def build_stage1_mixture(
    roots: Mapping[str, str | os.PathLike],
    weights: Mapping[str, float] | None = None,
    length: int | None = None,
    seed: int = 0,
    transform: Any = None,
    dataset_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
    **common_kwargs: Any,
) -> StereoMixture:
    """The stage-1 synthetic mixture over the datasets the user has.

    Args:
        roots: registry name → root, for any subset of :data:`STAGE1_DATASETS` (at least one).
        weights: optional registry name → weight; default: by dataset size.
        length: items per epoch (default: all pairs).
        seed, transform: see :class:`StereoMixture`.
        dataset_kwargs: per-dataset keyword arguments (e.g. ``{"sceneflow": {"passes": ("clean", "final")}}``).
        **common_kwargs: keyword arguments for every dataset (``max_disparity``, ``on_error``, ``cache_dir``...).
    """
    from las2.data.datasets import build_dataset

    unknown = set(roots) - set(STAGE1_DATASETS)
    if unknown:
        raise DatasetError(f"not stage-1 datasets: {sorted(unknown)}; stage 1 uses {', '.join(STAGE1_DATASETS)}")
    if not roots:
        raise DatasetError(f"no stage-1 dataset roots given; stage 1 uses {', '.join(STAGE1_DATASETS)}")
    missing = [n for n in STAGE1_DATASETS if n not in roots]
    if missing:
        log.warning("stage-1 mixture without %s", ", ".join(missing))
    names = [n for n in STAGE1_DATASETS if n in roots]
    per = dataset_kwargs or {}
    datasets = [build_dataset(n, roots[n], **{**common_kwargs, **per.get(n, {})}) for n in names]
    w = None if weights is None else [float(weights.get(n, 0.0)) for n in names]
    return StereoMixture(datasets, w, length=length, seed=seed, transform=transform, names=names)
