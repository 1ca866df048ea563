"""One colour rule for every colour image (predict, video, eval, demo): 1st–99th percentile of the valid
disparities, the top widened by 10 % of that span; ``--vmin/--vmax`` fix it, and ``predict`` prints it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from las2.outputs import COLOUR_MARGIN, colorize, colour_range, describe_colour_ranges, turbo


def _outlier_map() -> np.ndarray:
    """A 100×200 map of 5..28 px with 0.5 % outliers at 188 px, a NaN hole and invalid zeros (SGBM-like)."""
    rng = np.random.default_rng(3)
    d = rng.uniform(5.0, 28.0, size=(100, 200))
    d.flat[rng.choice(d.size, 100, replace=False)] = 188.0
    d[10:20, 10:20] = np.nan
    d[50, :50] = 0.0
    return d.astype(np.float32)


def test_range_is_the_percentiles_of_the_valid_disparities_plus_a_margin() -> None:
    d = _outlier_map()
    valid = np.isfinite(d) & (d > 0)
    p1, p99 = np.percentile(d[valid].astype(np.float64), [1, 99])
    lo, hi = colour_range(d)
    assert lo == pytest.approx(p1) and hi == pytest.approx(p99 + COLOUR_MARGIN * (p99 - p1))
    assert 5.0 <= lo < 6.0 and 28.0 < hi < 31.0  # the 188 px outliers do not stretch the range
    # the map's own colours use that range: 28 px is near the hot end, not the washed-out blue of min..max
    rgb = colorize(d)
    np.testing.assert_array_equal(rgb[valid], turbo((d[valid].astype(np.float64) - lo) / (hi - lo)))
    assert rgb[15, 15].tolist() == [0, 0, 0]  # NaN: black
    near = turbo(np.array([(28.0 - lo) / (hi - lo)]))[0]
    assert near[0] > 150 and near[2] < 100  # red, not blue


def test_fixed_ends_and_masks() -> None:
    d = _outlier_map()
    assert colour_range(d, vmin=0.0, vmax=120.0) == (0.0, 120.0)
    lo, hi = colour_range(d, vmin=2.0)
    assert lo == 2.0 and hi == pytest.approx(colour_range(d)[1])
    lo, hi = colour_range(d, vmax=3.0)  # a fixed top below the percentiles still gives a range
    assert lo < hi == 3.0
    mask = np.zeros(d.shape, bool)
    mask[:, 100:] = True
    sub = d[:, 100:]
    assert colour_range(d, mask) == pytest.approx(colour_range(sub))
    assert colour_range(np.full((4, 4), np.nan)) == (0.0, 1.0)
    lo, hi = colour_range(np.full((4, 4), 7.0))  # a constant map
    assert lo == 7.0 and hi > lo


def test_video_and_eval_images_use_the_same_rule() -> None:
    from las2.eval.visualize import colorize_disparity
    from las2.rig import video

    assert video.colour_range is colour_range
    d = _outlier_map()
    np.testing.assert_array_equal(colorize_disparity(d), colorize_disparity(d, *colour_range(d)))
    lo, hi = colour_range(d)
    t = np.clip((d[20:, 20:] - lo) / (hi - lo), 0, 1)
    # the eval ramp is monotone in the normalised value: the darkest pixel is the smallest disparity
    shade = colorize_disparity(d)[20:, 20:].astype(int).sum(-1)
    finite = np.isfinite(t)
    assert shade[finite].argmin() == np.where(finite, t, np.inf).argmin()


def test_descriptions_name_the_range_and_the_options() -> None:
    one = describe_colour_ranges([(5.04, 30.96)])
    assert "5.0-31.0 px" in one and "--vmin 5.0 --vmax 31.0" in one
    many = describe_colour_ranges([(5.0, 30.0), (2.0, 40.0)])
    assert "--vmin 2.0 --vmax 40.0" in many
    assert describe_colour_ranges([(0.0, 120.0)], fixed=True) == "colours: 0.0-120.0 px (--vmin/--vmax)"


def test_predict_prints_the_range_it_coloured_with(tmp_path: Path, capsys) -> None:
    pytest.importorskip("cv2")
    from skimage.data import stereo_motorcycle

    from las2.cli import main
    from las2.data.formats import read_pfm

    left, right, _ = stereo_motorcycle()
    for name, image in (("left.png", left), ("right.png", right)):
        Image.fromarray(np.ascontiguousarray(image[200:296, 300:556])).save(tmp_path / name)
    pair = [str(tmp_path / "left.png"), str(tmp_path / "right.png")]
    out = tmp_path / "out"
    assert main(["predict", *pair, "-o", str(out), "--model", "sgbm", "--save", "pfm,color"]) == 0
    err = capsys.readouterr().err
    found = re.search(r"colours: ([\d.]+)-([\d.]+) px .*--vmin ([\d.]+) --vmax ([\d.]+)", err)
    assert found, err
    lo, hi = colour_range(read_pfm(out / "left_disp.pfm"))
    assert float(found[1]) == pytest.approx(lo, abs=0.05) and float(found[2]) == pytest.approx(hi, abs=0.05)
    colour = np.asarray(Image.open(out / "left_color.png"))
    np.testing.assert_array_equal(colour, colorize(read_pfm(out / "left_disp.pfm")))
    # the printed options give the same range in another run
    fixed = tmp_path / "fixed"
    assert main(["predict", *pair, "-o", str(fixed), "--model", "sgbm", "--save", "color", "--vmin", found[3]]
                + ["--vmax", found[4]]) == 0  # fmt: skip
    assert "(--vmin/--vmax)" in capsys.readouterr().err
    again = np.asarray(Image.open(fixed / "left_color.png")).astype(int)
    assert np.abs(again - colour).max() <= 12  # the same colours up to the printed rounding (0.05 px)
