"""Inference: one matcher protocol and one predict pipeline for every backend.

A matcher has ``predict(left, right) → StereoPrediction`` (disparity in px, H×W, confidence in [0, 1]):

- :mod:`las2.inference.api`: :class:`StereoMatcher` (a LAS2 network with PyTorch);
- :mod:`las2.inference.classical`: OpenCV SGBM and its ground-truth-range oracle;
- :mod:`las2.inference.matchers`: :func:`build_matcher`, the one factory behind ``las2 predict``, ``eval`` and
  ``bench`` (network, exported ONNX graph or SGBM by name);
- :mod:`las2.inference.padding`, :mod:`las2.inference.scaling`: padding to the network's size multiple, and
  running at a smaller scale;
- :mod:`las2.inference.image_input`: images from files, PIL, arrays or tensors to uint8 RGB;
- :mod:`las2.inference.pipeline`: many pairs through one matcher, reading and writing in background threads;
- :mod:`las2.inference.prediction`: :class:`StereoPrediction`.

The names below load their module on first use.
"""

from __future__ import annotations

from las2._package import lazy_getattr

_LAZY = {
    "StereoMatcher": "las2.inference.api",
    "StereoPrediction": "las2.inference.prediction",
    "InputPadder": "las2.inference.padding",
    "build_matcher": "las2.inference.matchers",
    "load_image": "las2.inference.image_input",
    "run_pipeline": "las2.inference.pipeline",
}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
