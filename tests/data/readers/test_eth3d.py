"""ETH3D reader on the real sample in ``../shared/data`` (skipped when absent)."""

from __future__ import annotations

import pytest

from las2.data.readers import build_dataset


def test_real_eth3d(shared_dir, disp_scale_check):
    x = build_dataset("eth3d", shared_dir / "data" / "ETH3D")[0]
    assert x["left"].shape == (490, 941, 3) and x["meta"]["name"] == "playground_1l"
    assert x["valid"].mean() == pytest.approx(0.496, abs=0.002)
    assert x["nonocc"] is None  # this sample ships without mask0nocc.png
    assert x["meta"]["calib"]["baseline"] == pytest.approx(59.5549) and x["meta"]["calib"]["doffs"] == 0
    e = disp_scale_check(x, x["valid"])
    assert e[1.0] < e[0.5] and e[1.0] < e[2.0]
