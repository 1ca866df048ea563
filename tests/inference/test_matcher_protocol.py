"""The matcher protocol and the one predict pipeline (las2.inference.protocol)."""

from __future__ import annotations

import numpy as np
import pytest

from las2.errors import InputError
from las2.inference.prediction import StereoPrediction
from las2.inference.protocol import Matcher, PairPipeline


class ConstantMatcher(PairPipeline):
    """Answers the left image's red channel as disparity; records the pair sizes it is run on."""

    model_name = "constant"

    def __init__(self):
        self.sizes = []

    @property
    def max_disparity(self) -> float:
        return 10.0

    def run_pairs(self, pairs, confidence):
        self.sizes.append([p[0].shape for p in pairs])
        return [
            StereoPrediction(left[..., 0].astype(np.float32), np.ones(left.shape[:2], np.float32)) for left, _ in pairs
        ]


def _pair(h=64, w=96, value=4):
    return np.full((h, w, 3), value, np.uint8), np.zeros((h, w, 3), np.uint8)


def test_pipeline_reads_checks_scales_and_drops_confidence():
    matcher = ConstantMatcher()
    assert isinstance(matcher, Matcher)
    result = matcher.predict(*_pair())
    assert result.disparity.shape == (64, 96) and result.confidence is not None
    assert float(result.disparity.mean()) == 4.0
    bare = matcher.predict(*_pair(), confidence=False)
    assert bare.confidence is None
    # max_disp 20 with a 10 px matcher: run at half size, disparities doubled back at full size
    scaled = matcher.predict(*_pair(), max_disp=20)
    assert matcher.sizes[-1] == [(32, 48, 3)]
    assert scaled.disparity.shape == (64, 96) and float(np.median(scaled.disparity)) == pytest.approx(8.0, abs=0.1)
    with pytest.raises(InputError, match="differ in size"):
        matcher.predict(np.zeros((64, 96, 3), np.uint8), np.zeros((64, 80, 3), np.uint8))
    with pytest.raises(InputError, match="one size"):
        matcher.predict_batch([_pair()[0], _pair(64, 128)[0]], [_pair()[1], _pair(64, 128)[1]])


def test_sgbm_runs_the_same_pipeline_and_keeps_grey_input():
    pytest.importorskip("cv2")
    from las2.data.synthetic import render_pair
    from las2.inference.sgbm import SGBMMatcher

    s = render_pair(3, 96, 192)
    sgbm = SGBMMatcher(max_disp=64)
    assert isinstance(sgbm, PairPipeline) and sgbm.max_disparity == 63.0
    full = sgbm.predict(s["left"], s["right"])
    np.testing.assert_array_equal(full.disparity, sgbm.match(s["left"], s["right"]).disparity)
    half = sgbm.predict(s["left"], s["right"], scale=0.5)
    assert half.disparity.shape == full.disparity.shape
    grey = sgbm.read_image(s["left"][..., 0])
    assert grey.ndim == 2  # grey stays grey for SGBM (its penalties depend on the channel count)
