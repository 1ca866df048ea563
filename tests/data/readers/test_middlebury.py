"""Middlebury reader on the real sample in ``../shared/data`` (skipped when absent)."""

from __future__ import annotations

import pytest

from las2.data.readers import build_dataset
from las2.errors import DatasetError


def test_real_middlebury(shared_dir, disp_scale_check):
    for root in (shared_dir / "data" / "MiddEval3", shared_dir / "data"):
        ds = build_dataset("middlebury-q", root)
        assert len(ds) == 1
    x = ds[0]
    assert x["left"].shape == (497, 741, 3) and x["meta"]["name"] == "Motorcycle"
    assert int(x["nonocc"].sum()) == 319_078 and int((~x["valid"]).sum()) == 7_684
    assert x["meta"]["calib"]["doffs"] == pytest.approx(32.778) and x["meta"]["calib"]["ndisp"] == 70
    e = disp_scale_check(x, x["nonocc"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]
    with pytest.raises(DatasetError, match="Expected layout"):
        build_dataset("middlebury-h", shared_dir / "data" / "MiddEval3")
