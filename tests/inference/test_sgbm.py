import numpy as np
import pytest

cv2 = pytest.importorskip("cv2", reason="SGBM needs opencv-python-headless (extra las2[sgbm])")

from las2.errors import InputError  # noqa: E402
from las2.inference.sgbm import SGBMMatcher, StereoPrediction, fill_invalid  # noqa: E402


def _shifted_pair(d=8, h=48, w=160, seed=0):
    """Random texture; the right view is the left one shifted so that left x matches right x - d."""
    rng = np.random.default_rng(seed)
    left = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3)).astype(np.uint8), (3, 3), 0)
    right = np.empty_like(left)
    right[:, : w - d] = left[:, d:]
    right[:, w - d :] = left[:, w - d :]
    return left, right


def test_recovers_constant_shift_with_confidence():
    left, right = _shifted_pair(d=8)
    out = SGBMMatcher(max_disp=32).predict(left, right)
    assert isinstance(out, StereoPrediction)
    disp, conf = out  # also a (disparity, confidence) tuple
    assert disp.dtype == np.float32 and conf.dtype == np.float32
    assert disp.shape == conf.shape == left.shape[:2]
    # thanks to the border padding, columns left of the search range (x < 32) are matched too
    interior = np.s_[4:-4, 12:-4]
    assert np.mean(np.abs(disp[interior] - 8) < 0.5) > 0.95
    assert np.isfinite(disp).all()
    assert conf.min() >= 0 and conf.max() <= 1
    assert conf[interior].mean() > 0.9
    # the first 8 columns have no match inside the right image: never confirmed by the left-right check
    assert (conf[:, :8] <= 0.5).all()


def test_lr_check_off_gives_binary_confidence():
    left, right = _shifted_pair(d=5)
    out = SGBMMatcher(max_disp=16, lr_check=False).predict(left, right)
    assert set(np.unique(out.confidence)) <= {0.0, 1.0}


def test_fill_invalid_uses_background_neighbour():
    d = np.array([[5, 0, 0, 9, 0], [0, 0, 0, 0, 0], [0, 4, 0, 0, 0]], np.float32)
    valid = d > 0
    filled = fill_invalid(d, valid)
    assert filled[0].tolist() == [5, 5, 5, 9, 9]  # min(left 5, right 9) inside, one-sided at the end
    assert filled[1].tolist() == [5] * 5  # empty row: median of all valid values (4, 5, 9)
    assert filled[2].tolist() == [4] * 5


def test_disparity_range_for_ground_truth_range():
    m = SGBMMatcher.for_range(20.3, 60.2)
    assert m.min_disp == 20 and m.num_disp % 16 == 0 and m.max_disp >= 61
    left, right = _shifted_pair(d=30, w=200)
    disp = m.predict(left, right).disparity
    assert np.median(disp[:, 100:-4]) == pytest.approx(30, abs=0.5)


def test_accepts_gray_float_and_rejects_bad_input():
    left, right = _shifted_pair(d=6)
    m = SGBMMatcher(max_disp=16)
    gray = m.predict(left[..., 0].astype(np.float32), right[..., 0].astype(np.float32)).disparity
    assert np.median(gray[:, 40:]) == pytest.approx(6, abs=0.5)
    with pytest.raises(InputError):
        m.predict(left, right[:, :-1])
    with pytest.raises(InputError):
        SGBMMatcher(num_disp=20)
    with pytest.raises(InputError):
        SGBMMatcher(block_size=4)
