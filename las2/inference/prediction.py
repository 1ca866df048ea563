"""The result every matcher returns for one pair (LAS2 models, SGBM, ONNX graphs)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass
class StereoPrediction:
    """Result for one pair.

    Attributes:
        disparity: float32 H×W, left-view disparity in pixels of the input resolution (x_right = x_left − d).
        confidence: float32 H×W in [0, 1] (see :meth:`las2.StereoMatcher.predict`), or None if the matcher has
            none or it was not asked for (``predict(..., confidence=False)``).

    Unpacks as ``disparity, confidence = prediction``.
    """

    disparity: np.ndarray
    confidence: np.ndarray | None

    def __iter__(self) -> Iterator[np.ndarray | None]:
        return iter((self.disparity, self.confidence))
