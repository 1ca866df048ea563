"""The trainer's data stream: dataset mixing, per-sample seeded augmentation, worker independence, resuming."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from las2.data.augmentation import random_crop
from las2.data.readers import build_dataset, write_fake_dataset
from las2.data.synthetic import SyntheticStereoDataset
from las2.errors import InputError
from las2.train.batches import BatchStream, KeyedDataset, MixedDataset, collate_batch


def _crop(size: tuple[int, int]):
    return lambda sample, rng: random_crop(sample, size, rng)


class _Items:
    def __init__(self, tag: int, n: int) -> None:
        self.tag, self.n = tag, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> tuple[int, int]:
        return (self.tag, i)


def test_mixed_dataset_repeats_each_dataset():
    mix = MixedDataset([_Items(0, 3), _Items(1, 2)], [1, 2])
    assert len(mix) == 7
    assert [mix[i] for i in range(7)] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 0), (1, 1)]
    with pytest.raises(InputError):
        MixedDataset([_Items(0, 3)], [0])


def test_augmentation_is_seeded_per_sample_and_epoch(tmp_path):
    write_fake_dataset("folder", tmp_path, 2, 40, 80)
    base = build_dataset("folder", tmp_path)
    keyed = KeyedDataset(base, _crop((16, 32)), seed=1)
    assert keyed[(0, 1)]["meta"]["crop"] == keyed[(0, 1)]["meta"]["crop"]
    assert keyed[1]["meta"]["crop"] == keyed[(0, 1)]["meta"]["crop"]  # a plain index is epoch 0
    assert keyed[(0, 1)]["left"].shape == (16, 32, 3)
    crops = {keyed[(e, 1)]["meta"]["crop"] for e in range(6)}
    assert len(crops) > 1  # the augmentation stream changes with the epoch ...
    y0, x0, h, w = keyed[(3, 1)]["meta"]["crop"]
    np.testing.assert_array_equal(keyed[(3, 1)]["left"], base[1]["left"][y0 : y0 + h, x0 : x0 + w])  # ... the pair not


def test_loader_results_do_not_depend_on_workers():
    keyed = KeyedDataset(SyntheticStereoDataset(4, 32, 64, seed=2), _crop((16, 32)), seed=5)
    runs = []
    for workers in (0, 1):
        loader = DataLoader(keyed, batch_size=2, num_workers=workers, collate_fn=collate_batch)
        runs.append([b["left"] for b in loader] + [b["disparity"] for b in loader])
    for a, b in zip(*runs, strict=True):
        assert torch.equal(a, b)


def test_batch_stream_resumes_at_a_saved_position():
    keyed = KeyedDataset(SyntheticStereoDataset(7, 32, 64, seed=4), _crop((16, 32)), seed=9)
    stream = BatchStream(keyed, per_device=2, rank=0, world_size=1, seed=9)
    batches, states = [], []
    for _ in range(5):  # 3 batches an epoch (the odd sample is dropped): crosses into epoch 1
        states.append(stream.state())
        batches.append(stream.next()["left"])
    assert states[3] == {"epoch": 0, "offset": 6} and stream.state() == {"epoch": 1, "offset": 4}
    assert not torch.equal(batches[0], batches[3])  # epoch 1 is shuffled differently
    resumed = BatchStream(keyed, per_device=2, rank=0, world_size=1, seed=9)
    resumed.set_position(**states[2])
    for expected in batches[2:]:
        assert torch.equal(resumed.next()["left"], expected)
