import numpy as np

from las2.eval.visualize import colorize_disparity, colorize_error


def test_colorize_disparity_range_and_invalid():
    d = np.array([[0.0, 50.0, 100.0, np.inf]], np.float32)
    rgb = colorize_disparity(d, vmax=100.0)
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8
    assert rgb[0, 3].tolist() == [0, 0, 0]  # non-finite pixel is black
    assert rgb[0, 0].sum() < rgb[0, 2].sum()  # far (small disparity) darker than near


def test_colorize_error_relative_to_threshold():
    gt = np.full((1, 4), 10.0, np.float32)
    pred = np.array([[10.0, 13.0, 30.0, 10.0]], np.float32)
    mask = np.array([[True, True, True, False]])
    rgb = colorize_error(pred, gt, mask, threshold=3.0)
    assert rgb[0, 3].tolist() == [0, 0, 0]  # not scored
    assert rgb[0, 0, 2] > rgb[0, 0, 0]  # no error: blue
    assert rgb[0, 2, 0] > rgb[0, 2, 2]  # large error: red
    assert rgb[0, 1].tolist() == [254, 224, 144]  # exactly at the threshold
