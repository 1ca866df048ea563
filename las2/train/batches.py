"""Training data plumbing: dataset specs → a resumable, rank-sharded stream of collated batches.

Reproducibility: the sampler is a :class:`torch.utils.data.DistributedSampler` (shuffled with ``seed + epoch``)
that yields ``(epoch, index)`` keys, and every sample's augmentation draws from a generator seeded by
``(seed, epoch, index)``. A batch is therefore a pure function of the position in the stream, whatever the
number of loader workers, and resuming at a saved ``(epoch, offset)`` replays the same batches.

With W processes the global batch of step s is the same set of samples as one process with a W× larger
per-device batch (rank r takes every W-th index of the epoch permutation).
"""

from __future__ import annotations

import bisect
import signal
from collections.abc import Callable, Iterator
from itertools import islice
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from las2.errors import DatasetError, InputError

Sample = dict[str, Any]
Transform = Callable[[Sample, np.random.Generator], Sample]


class MixedDataset(Dataset):
    """Concatenation of datasets, each repeated ``repeats[i]`` times (integer mixing weights)."""

    def __init__(self, datasets: list[Any], repeats: list[int] | None = None) -> None:
        repeats = repeats or [1] * len(datasets)
        if len(repeats) != len(datasets) or any(int(r) < 1 for r in repeats):
            raise InputError("dataset repeats must be positive integers, one per dataset")
        self.datasets, self.repeats = datasets, [int(r) for r in repeats]
        self.lengths = [len(d) for d in datasets]
        self.offsets = np.cumsum([0] + [n * r for n, r in zip(self.lengths, self.repeats, strict=True)]).tolist()

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, index: int) -> Sample:
        k = bisect.bisect_right(self.offsets, index) - 1
        return self.datasets[k][(index - self.offsets[k]) % self.lengths[k]]


class KeyedDataset(Dataset):
    """Wraps a dataset so that ``ds[(epoch, index)]`` applies ``transform(sample, rng)`` with a generator
    seeded by ``(seed, epoch, index)``."""

    def __init__(self, base: Any, transform: Transform | None, seed: int) -> None:
        self.base, self.transform, self.seed = base, transform, int(seed)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, key: tuple[int, int] | int) -> Sample:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        sample = self.base[index]
        if self.transform is not None:
            rng = np.random.default_rng([self.seed, int(epoch), int(index), 0x7A1])
            sample = self.transform(sample, rng)
        return sample


class ResumableDistributedSampler(DistributedSampler):
    """A :class:`DistributedSampler` that yields ``(epoch, index)`` keys and can start mid-epoch."""

    def __init__(self, dataset: Any, num_replicas: int, rank: int, seed: int, shuffle: bool = True) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed)
        self.start = 0

    def set_position(self, epoch: int, start: int) -> None:
        self.set_epoch(int(epoch))
        self.start = int(start)

    def __iter__(self) -> Iterator[tuple[int, int]]:  # type: ignore[override]
        for index in islice(super().__iter__(), self.start, None):
            yield (self.epoch, int(index))

    def __len__(self) -> int:
        return max(self.num_samples - self.start, 0)


def _ignore_sigint(_worker_id: int) -> None:
    """Loader workers ignore Ctrl-C; the main process saves a checkpoint and stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def collate_batch(samples: list[Sample]) -> dict[str, Any]:
    """:func:`las2.data.collate.collate_stereo` plus the stage-2 student views (``left_student``,
    ``right_student``: float32 B×3×H×W in 0..255) when the samples carry them."""
    from las2.data.collate import collate_stereo

    extra = {k: [s.pop(k) for s in samples] for k in ("left_student", "right_student") if k in samples[0]}
    batch = dict(collate_stereo(samples))
    for key, images in extra.items():
        batch[key] = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float().contiguous()
    return batch


class BatchStream:
    """Endless iterator of per-process batches with a saveable position ``(epoch, offset)``.

    ``offset`` counts the samples of the current epoch this process has consumed. Batches are
    ``per_device`` samples; an incomplete last batch of an epoch is dropped.
    """

    def __init__(
        self,
        dataset: KeyedDataset,
        per_device: int,
        rank: int,
        world_size: int,
        seed: int,
        num_workers: int = 0,
        pin_memory: bool = False,
    ) -> None:
        self.sampler = ResumableDistributedSampler(dataset, world_size, rank, seed)
        if self.sampler.num_samples < per_device:
            raise DatasetError(
                f"the training set has {len(dataset)} samples: too few for {world_size} process(es) × "
                f"per-device batch {per_device}"
            )
        self.loader = DataLoader(
            dataset,
            batch_size=per_device,
            sampler=self.sampler,
            drop_last=True,
            num_workers=num_workers,
            collate_fn=collate_batch,
            pin_memory=pin_memory,
            worker_init_fn=_ignore_sigint if num_workers else None,
            persistent_workers=False,
        )
        self.per_device = per_device
        self.epoch, self.offset = 0, 0
        self._it: Iterator[dict[str, Any]] | None = None

    def set_position(self, epoch: int, offset: int) -> None:
        self.epoch, self.offset = int(epoch), int(offset)
        self._it = None

    def state(self) -> dict[str, int]:
        return {"epoch": self.epoch, "offset": self.offset}

    def next(self) -> dict[str, Any]:
        while True:
            if self._it is None:
                self.sampler.set_position(self.epoch, self.offset)
                self._it = iter(self.loader)
            try:
                batch = next(self._it)
            except StopIteration:
                self.epoch, self.offset, self._it = self.epoch + 1, 0, None
                continue
            self.offset += self.per_device
            return batch

    def close(self) -> None:
        self._it = None
