"""The classical matchers (OpenCV StereoSGBM): which names mean one, and building it.

The one place that decides "is it SGBM?" (:func:`is_classical`); :func:`las2.inference.matchers.build_matcher` and
:class:`las2.StereoMatcher` ask it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from las2.errors import InputError

CLASSICAL = ("sgbm",)
"""Names of the classical matchers (OpenCV StereoSGBM; needs ``las2[sgbm]``)."""

SGBM_RANGES = ("fixed", "gt")


def is_classical(name: Any) -> bool:
    """Whether ``name`` names a classical matcher (``sgbm``): no weights, no torch model, any input size."""
    return isinstance(name, str) and name.strip().lower() in CLASSICAL


def size_multiple(name: Any) -> int:
    """Input sizes the matcher takes unpadded (``las2 bench`` times unpadded inputs): 1 for classical matchers,
    32 for the networks."""
    return 1 if is_classical(name) else 32


def check_no_weights(name: str, weights: Any) -> None:
    """Refuse weights for a classical matcher (``"default"`` and random are accepted: there is nothing to load)."""
    from las2.weights_spec import weights_spec

    if is_classical(name) and weights_spec(weights) not in (None, "default"):
        raise InputError(f"{name} is a classical matcher without weights; drop the weights ({weights})")


def build_classical(
    name: str, threads: int | None = None, max_disp: float | None = None, sgbm_range: str = "fixed"
) -> Any:
    """The classical matcher ``name`` itself (``predict(left, right)`` on uint8 RGB).

    ``max_disp``: the largest disparity searched (px, default the matcher's 192); ``sgbm_range="gt"``: each
    image's ground-truth range instead (:class:`GroundTruthRangeSGBM`, an oracle setting for
    evaluation; it needs the ground truth, through ``predict_sample``).
    """
    if not is_classical(name):
        raise InputError(f"{name!r} is not a classical matcher; choose one of: {', '.join(CLASSICAL)}")
    if sgbm_range not in SGBM_RANGES:
        raise InputError(f"sgbm_range must be one of {', '.join(SGBM_RANGES)}, got {sgbm_range!r}")
    if sgbm_range == "gt":
        return GroundTruthRangeSGBM(threads=threads)
    from las2.inference.sgbm import SGBMMatcher

    kwargs = {} if max_disp is None else {"max_disp": int(round(max_disp))}
    return SGBMMatcher(threads=threads, **kwargs)


def is_classical_matcher(obj: Any) -> bool:
    """Whether ``obj`` is a classical matcher object (e.g. an :class:`las2.inference.sgbm.SGBMMatcher` you
    configured), as opposed to a torch module or a name."""
    from las2.inference.sgbm import SGBMMatcher

    return isinstance(obj, SGBMMatcher)


class GroundTruthRangeSGBM:
    """OpenCV SGBM that searches, per image, the disparity range of its ground truth (an oracle setting that
    favours the baseline: ``[floor(min d_gt), ceil(max d_gt)]`` widened to a multiple of 16, ``min ≥ 0``).

    The evaluation loop calls :meth:`predict_sample` (which sees the ground truth) instead of ``predict``.
    ``**sgbm_kwargs`` go to :class:`las2.inference.sgbm.SGBMMatcher` (block size, penalties, ...).
    """

    model_name = "sgbm-gt-range"

    def __init__(self, threads: int | None = None, **sgbm_kwargs: Any) -> None:
        self.threads = threads
        self.sgbm_kwargs = sgbm_kwargs
        self.last_range: tuple[float, float] | None = None

    def predict_sample(self, sample: dict[str, Any]) -> Any:
        from las2.inference.sgbm import SGBMMatcher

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
