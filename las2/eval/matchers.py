"""Which matcher a model name means: a LAS2 model (via :class:`las2.StereoMatcher`) or the SGBM baseline."""

from __future__ import annotations

SGBM_NAMES = ("sgbm",)


def is_sgbm(model: str) -> bool:
    """Whether ``model`` names the OpenCV SGBM baseline."""
    return isinstance(model, str) and model.lower() in SGBM_NAMES
