"""The confidence map: its definition, no 8-px grid on real pairs, and informative (sparsification AUC)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.ndimage import uniform_filter

import las2
from las2.eval.sparsification import sparsification
from las2.models.confidence import confidence_map, matching_spread, quarter_confidence, smooth_binomial
from las2.models.pretrained import SHIPPED, default_model

GREY = 255.0  # the confidence PNG stores confidence × 255


def periodic_amplitude(image: np.ndarray, period: int = 8) -> float:
    """Peak-to-peak amplitude of the ``period``-periodic component of an H×W map.

    The map minus its period×period moving average keeps the periodic pattern and the fine detail; averaging that
    over all pixels of one phase (y mod period, x mod period) cancels the detail and leaves the pattern.
    """
    x = image.astype(np.float64)
    residual = x - uniform_filter(x, size=period, mode="nearest")
    h, w = (s // period * period for s in x.shape)
    pattern = residual[:h, :w].reshape(h // period, period, w // period, period).mean(axis=(0, 2))
    return float(pattern.max() - pattern.min())


def fft_peak_ratio(image: np.ndarray, period: int = 8) -> float:
    """Power at 1/period cycles per pixel over the median power of nearby frequencies (row and column spectra)."""
    x = image.astype(np.float64) - image.mean()
    ratios = []
    for axis in (0, 1):
        power = (np.abs(np.fft.rfft(x, axis=axis)) ** 2).mean(axis=1 - axis)
        k = int(np.argmin(np.abs(np.fft.rfftfreq(x.shape[axis]) - 1.0 / period)))
        nearby = np.r_[power[k - 6 : k - 1], power[k + 2 : k + 7]]
        ratios.append(power[k - 1 : k + 2].max() / np.median(nearby))
    return float(max(ratios))


def test_spread_of_known_distributions() -> None:
    prob = torch.zeros(1, 48, 1, 3)
    prob[0, 10, 0, 0] = 1.0  # one hypothesis
    prob[0, [9, 11], 0, 1] = 0.5  # σ = 1
    prob[0, [5, 30], 0, 2] = 0.5  # σ = 12.5
    disp = (prob * torch.arange(48.0).view(1, -1, 1, 1)).sum(1, keepdim=True)
    torch.testing.assert_close(matching_spread(prob, disp)[0, 0, 0], torch.tensor([0.0, 1.0, 12.5]))


def test_spread_is_the_same_for_channels_last_probabilities() -> None:
    torch.manual_seed(0)
    prob = torch.softmax(torch.randn(2, 48, 6, 9) * 3, dim=1)
    disparity = (prob * torch.arange(48.0).view(1, -1, 1, 1)).sum(dim=1, keepdim=True)
    expected = matching_spread(prob, disparity)
    out = matching_spread(prob.contiguous(memory_format=torch.channels_last), disparity)
    assert out.shape == (2, 1, 6, 9)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)


def test_binomial_filter_removes_the_two_pixel_pattern_and_keeps_ramps() -> None:
    y, x = torch.meshgrid(torch.arange(12.0), torch.arange(16.0), indexing="ij")
    checker = ((y + x) % 2).view(1, 1, 12, 16)
    rows = (y % 2).view(1, 1, 12, 16)
    ramp = (0.1 * x + 0.05 * y).view(1, 1, 12, 16)
    for pattern in (checker, rows):
        inner = smooth_binomial(pattern)[..., 1:-1, 1:-1]
        torch.testing.assert_close(inner, torch.full_like(inner, 0.5))
    torch.testing.assert_close(smooth_binomial(ramp)[..., 1:-1, 1:-1], ramp[..., 1:-1, 1:-1])


def test_confidence_map_shape_range_and_dtype() -> None:
    torch.manual_seed(0)
    prob = torch.softmax(3 * torch.randn(2, 48, 8, 12), dim=1).half()
    disp = (prob.float() * torch.arange(48.0).view(1, -1, 1, 1)).sum(1, keepdim=True)
    conf = confidence_map(prob, disp, (32, 48))
    assert conf.shape == (2, 1, 32, 48) and conf.dtype == torch.float32
    assert conf.min() >= 0 and conf.max() <= 1
    # mean preserved up to the borders: bilinear resizing by an integer factor of a smoothed map
    assert abs(conf.mean().item() - quarter_confidence(prob, disp).mean().item()) < 0.02


@pytest.fixture(scope="module")
def shipped_matcher() -> las2.StereoMatcher:
    if not SHIPPED:
        pytest.skip("no weights ship with this build")
    return las2.StereoMatcher(default_model(), device="cpu")


@pytest.fixture(scope="module")
def motorcycle(shipped_matcher) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scikit-image's Middlebury Motorcycle (ships with scikit-image): disparity, confidence, ground truth."""
    from skimage.data import stereo_motorcycle

    left, right, gt = stereo_motorcycle()
    result = shipped_matcher.predict(left, right)
    return result.disparity, result.confidence, np.asarray(gt, dtype=np.float32)


def _assert_no_grid(confidence: np.ndarray) -> None:
    # The former map (mass within ±1 hypothesis, resized without smoothing) measured 12–20 grey levels and
    # FFT peaks 4–6× their neighbours on these pairs.
    amplitude = periodic_amplitude(confidence) * GREY
    assert amplitude < 2.0, f"8-px pattern of {amplitude:.1f} grey levels"
    assert fft_peak_ratio(confidence) < 2.0


def test_no_8px_grid_on_a_real_pair(motorcycle) -> None:
    _, confidence, _ = motorcycle
    _assert_no_grid(confidence)


def test_no_8px_grid_on_eth3d(shared_dir, shipped_matcher) -> None:
    from las2.eval.benchmark_sets import load_benchmark

    sample = load_benchmark("eth3d", shared_dir / "data" / "ETH3D")[0]
    _assert_no_grid(shipped_matcher.predict(sample["left"], sample["right"]).confidence)


def test_confidence_is_informative_on_a_real_pair(motorcycle) -> None:
    """Removing the least confident pixels first lowers the EPE much faster than random removal (the former
    map: AUC 0.71 × random, EPE of the most confident half 0.70 × the full EPE; this one 0.57 × and 0.50 ×),
    and the values spread over [0, 1] instead of crowding near 1 (former mean 0.84)."""
    disparity, confidence, gt = motorcycle
    s = sparsification(disparity, gt, confidence, np.isfinite(gt) & (gt > 0))
    assert s.oracle_auc < s.auc < 0.65 * s.random_auc, s.summary()
    assert s.curve[s.fractions.index(0.5)] < 0.6 * s.curve[0]
    low, high = np.percentile(confidence, [5, 95])
    assert high - low > 0.4 and 0.2 < s.mean_confidence < 0.8
