"""The prediction files ``las2 predict`` writes (``las2.outputs``): colour map values and lossless PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from las2.eval.visualize import _TURBO
from las2.outputs import colorize, save_color, save_confidence, save_png16, turbo


def test_turbo_is_the_polynomial_fit_rounded_to_uint8() -> None:
    x = np.concatenate([np.linspace(0.0, 1.0, 1001), [-0.5, 1.5]])
    clipped = np.clip(x, 0.0, 1.0)
    expected = np.stack([np.polyval(coefficients[::-1], clipped) for coefficients in _TURBO], axis=-1)
    expected = (np.clip(expected, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    got = turbo(x)
    assert got.dtype == np.uint8 and got.shape == (x.size, 3)
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(turbo(x.reshape(1, -1)), expected[None])  # any shape


def test_written_pngs_are_lossless(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    disparity = (rng.random((37, 53)) * 90.0).astype(np.float32)
    disparity[0, 0] = np.nan
    save_color(tmp_path / "c.png", disparity)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "c.png")), colorize(disparity))
    save_png16(tmp_path / "d.png", np.nan_to_num(disparity))
    values = np.asarray(Image.open(tmp_path / "d.png")).astype(np.float64)
    np.testing.assert_allclose(values / 256.0, np.nan_to_num(disparity), atol=0.5 / 256 + 1e-6)
    confidence = rng.random((37, 53)).astype(np.float32)
    save_confidence(tmp_path / "q.png", confidence)
    np.testing.assert_array_equal(
        np.asarray(Image.open(tmp_path / "q.png")), (np.clip(confidence, 0, 1) * 255.0 + 0.5).astype(np.uint8)
    )
