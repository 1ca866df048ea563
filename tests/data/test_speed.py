"""The measurement helpers behind benchmarks/data_bench.py (tiny sizes)."""

from __future__ import annotations

import numpy as np

from las2.data.speed import bench_index, bench_loader, bench_synthetic, warp_error
from las2.data.synthetic import SyntheticStereoDataset


def test_warp_error_on_a_known_shift():
    rng = np.random.default_rng(0)
    right = rng.integers(0, 256, (10, 40, 3), dtype=np.uint8)
    left = np.zeros_like(right)
    left[:, 3:] = right[:, :-3]  # left(x) = right(x - 3)
    disp = np.full((10, 40), 3.0)
    mask = np.ones((10, 40), bool)
    assert warp_error(left, right, disp, mask) == 0.0
    assert warp_error(left, right, disp + 1, mask) > 20


def test_bench_helpers_run():
    idx = bench_index(1200, files_per_dir=100)
    assert idx["files"] == 1200 and idx["rebuilt_after_change"] and idx["pathlib_rglob_files"] == 1201
    syn = bench_synthetic(2, 48, 96)
    assert syn["pairs_per_s"] > 0 and syn["warp_mae_mean"] < 1.0
    rates = bench_loader(SyntheticStereoDataset(6, 32, 64), workers=(0,), num_samples=4, batch_size=2)
    assert rates[0] > 0
