"""las2: efficient zero-shot stereo matching with the Lite Any Stereo V2 model family.

``import las2`` is light: torch and the models load on first use of the names below.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from las2._package import __version__, lazy_getattr

_LAZY = {
    "create_model": "las2.models.registry",
    "list_models": "las2.models.registry",
    "load_weights": "las2.models.weights",
    "StereoMatcher": "las2.inference.api",
    "StereoPrediction": "las2.inference.prediction",
    "InputPadder": "las2.inference.padding",
}

__all__ = [
    "__version__",
    "InputPadder",
    "StereoMatcher",
    "StereoPrediction",
    "create_model",
    "list_models",
    "load_weights",
]

if TYPE_CHECKING:  # pragma: no cover
    from las2.inference.api import StereoMatcher
    from las2.inference.padding import InputPadder
    from las2.inference.prediction import StereoPrediction
    from las2.models.registry import create_model, list_models
    from las2.models.weights import load_weights


__getattr__ = lazy_getattr(__name__, _LAZY)
