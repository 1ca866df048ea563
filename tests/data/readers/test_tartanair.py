"""TartanAir reader: NaN depth is an error naming the file."""

from __future__ import annotations

import numpy as np
import pytest

from las2.data.readers import build_dataset, write_fake_dataset
from las2.errors import DatasetError


def test_tartanair_nan(tmp_path):
    write_fake_dataset("tartanair", tmp_path / "t", 1, 32, 64)
    npy = next((tmp_path / "t").rglob("*_left_depth.npy"))
    depth = np.load(npy)
    depth[1, 1] = np.nan
    np.save(npy, depth)
    with pytest.raises(DatasetError, match="NaN.*_left_depth.npy"):
        build_dataset("tartanair", tmp_path / "t")[0]
