"""Fixtures of the reader tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest


@pytest.fixture
def disp_scale_check() -> Callable[[dict, np.ndarray], dict[float, float]]:
    """``check(sample, mask)``: mean grey difference left vs right sampled at x - k·d for k in 0.5, 1, 2 over
    ``mask`` (the true scale k = 1 is best when the reader decodes the disparity correctly)."""

    def check(x: dict, mask: np.ndarray) -> dict[float, float]:
        lg = x["left"].astype(np.float64).mean(axis=2)
        rg = x["right"].astype(np.float64).mean(axis=2)
        h, w = lg.shape
        out = {}
        for k in (0.5, 1.0, 2.0):
            xr = np.arange(w)[None, :] - k * x["disparity"]
            ok = mask & (xr >= 0) & (xr <= w - 1)
            x0 = np.clip(np.floor(xr).astype(int), 0, w - 2)
            f = xr - x0
            rows = np.arange(h)[:, None]
            warped = rg[rows, x0] * (1 - f) + rg[rows, x0 + 1] * f
            out[k] = float(np.abs(warped - lg)[ok].mean())
        return out

    return check
