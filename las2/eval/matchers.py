"""Build the matcher an evaluation or benchmark runs: a LAS2 model or the classical SGBM baseline."""

from __future__ import annotations

from typing import Any

from las2.errors import InputError

SGBM_NAMES = ("sgbm",)


def is_sgbm(model: str) -> bool:
    """Whether ``model`` names the OpenCV SGBM baseline."""
    return isinstance(model, str) and model.lower() in SGBM_NAMES


RANDOM_WEIGHTS = ("random", "none")


def build_matcher(
    model: str, weights: str | None = "default", device: str = "cpu", max_disp: int = 192, **kwargs: Any
) -> Any:
    """Return an object with ``predict(left, right)`` for ``model``.

    ``"sgbm"`` gives :class:`las2.models.sgbm.SGBMMatcher` searching 0..``max_disp`` (``kwargs`` go to it;
    ``weights`` and ``device`` do not apply). Any other name (``las2-s``, ``las2-m``, ``las2-l``, ``las2-h``)
    goes to ``las2.StereoMatcher(model=..., weights=..., device=..., **kwargs)``; ``weights`` is passed on
    (``"default"``: the shipped weights; None, ``"random"`` or ``"none"``: random initialisation).
    """
    if is_sgbm(model):
        from las2.models.sgbm import SGBMMatcher

        if weights not in (None, "default", *RANDOM_WEIGHTS):
            raise InputError("weights do not apply to the SGBM baseline")
        return SGBMMatcher(max_disp=max_disp, **kwargs)
    try:
        from las2.api import StereoMatcher
    except ImportError as exc:  # the model API is not part of this installation
        raise InputError(f"model {model!r} is not available: {exc}") from None
    if isinstance(weights, str) and weights.lower() in RANDOM_WEIGHTS:
        weights = None
    return StereoMatcher(model=model, weights=weights, device=device, **kwargs)
