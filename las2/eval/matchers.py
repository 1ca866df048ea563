"""Which matcher a model name means (a LAS2 model via :class:`las2.StereoMatcher`, or the SGBM baseline), and
the SGBM baseline given each image's ground-truth disparity range."""

from __future__ import annotations

from typing import Any

import numpy as np

SGBM_NAMES = ("sgbm",)


def is_sgbm(model: str) -> bool:
    """Whether ``model`` names the OpenCV SGBM baseline."""
    return isinstance(model, str) and model.lower() in SGBM_NAMES


class GroundTruthRangeSGBM:
    """OpenCV SGBM that searches, per image, the disparity range of its ground truth (an oracle setting that
    favours the baseline: ``[floor(min d_gt), ceil(max d_gt)]`` widened to a multiple of 16, ``min ≥ 0``).

    The evaluation loop calls :meth:`predict_sample` (which sees the ground truth) instead of ``predict``.
    ``**sgbm_kwargs`` go to :class:`las2.models.sgbm.SGBMMatcher` (block size, penalties, ...).
    """

    def __init__(self, threads: int | None = None, **sgbm_kwargs: Any) -> None:
        self.threads = threads
        self.sgbm_kwargs = sgbm_kwargs
        self.last_range: tuple[float, float] | None = None

    def predict_sample(self, sample: dict[str, Any]) -> Any:
        from las2.models.sgbm import SGBMMatcher

        gt = np.asarray(sample["disparity"], dtype=np.float32)
        known = np.isfinite(gt) & (gt > 0)
        if sample.get("valid") is not None:
            known &= np.asarray(sample["valid"], dtype=bool)
        if not known.any():
            matcher = SGBMMatcher(threads=self.threads, **self.sgbm_kwargs)
            self.last_range = None
        else:
            lo, hi = max(0.0, float(gt[known].min())), float(gt[known].max())
            matcher = SGBMMatcher.for_range(lo, hi, threads=self.threads, **self.sgbm_kwargs)
            self.last_range = (lo, hi)
        return matcher.predict(sample["left"], sample["right"])

    def predict(self, left: Any, right: Any) -> Any:
        raise TypeError("GroundTruthRangeSGBM needs the ground truth: call predict_sample(sample)")

    def __repr__(self) -> str:
        return f"GroundTruthRangeSGBM({self.sgbm_kwargs})"
