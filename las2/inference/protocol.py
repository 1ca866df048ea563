"""The matcher protocol and the one predict pipeline every backend runs.

A matcher answers ``predict(left, right, scale=None, max_disp=None, *, confidence=True) → StereoPrediction``
(:class:`Matcher`). :class:`PairPipeline` implements it once, for the PyTorch networks
(:class:`las2.StereoMatcher`), exported graphs on onnxruntime (:class:`las2.inference.onnx.OnnxMatcher`) and
OpenCV SGBM (:class:`las2.inference.sgbm.SGBMMatcher`):

read (:meth:`PairPipeline.read_image`, both views checked to be one size) → scale (``scale`` / ``max_disp``,
:func:`las2.inference.scaling.run_scaled`) → :meth:`PairPipeline.run_pairs`, where each backend pads to its size
multiple (:class:`las2.inference.padding.InputPadder`), runs, and crops back → confidence kept or dropped →
:class:`StereoPrediction` per pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any, Protocol, runtime_checkable

import numpy as np

from las2.errors import InputError
from las2.inference.prediction import StereoPrediction

Pair = tuple[np.ndarray, np.ndarray]
"""A decoded pair: left and right views, H×W×3 RGB (uint8, or float32 in 0..255) or what a backend reads."""


@runtime_checkable
class Matcher(Protocol):
    """What every las2 matcher offers; ``las2 predict``, ``eval`` and ``bench`` need nothing else."""

    model_name: str

    @property
    def max_disparity(self) -> float:
        """The largest disparity (px) the matcher searches at its input resolution."""
        ...

    def predict(
        self,
        left: Any,
        right: Any,
        scale: float | None = None,
        max_disp: float | None = None,
        *,
        confidence: bool = True,
    ) -> StereoPrediction:
        """Disparity (float32 H×W, px of the input resolution) and confidence (float32 H×W in [0, 1] or None)."""
        ...


class PairPipeline:
    """The predict pipeline, written once; a backend implements :meth:`run_pairs` (and may override
    :meth:`read_image` and :attr:`max_disparity`)."""

    @property
    def max_disparity(self) -> float:
        """The largest disparity (px) searched at the input resolution (192 for the LAS2 networks)."""
        return 192.0

    def read_image(self, image: Any) -> np.ndarray:
        """One view as the backend takes it: by default RGB H×W×3, uint8 sources kept uint8
        (:func:`las2.inference.image_input.to_rgb`)."""
        from las2.inference.image_input import to_rgb

        return to_rgb(image, keep_uint8=True)

    def run_pairs(self, pairs: list[Pair], confidence: bool) -> list[StereoPrediction]:
        """Match decoded pairs of one size at the working resolution (pad → run → crop back)."""
        raise NotImplementedError

    def predict(
        self,
        left: Any,
        right: Any,
        scale: float | None = None,
        max_disp: float | None = None,
        *,
        confidence: bool = True,
    ) -> StereoPrediction:
        """Disparity and confidence for one rectified pair.

        Args:
            left, right: image paths, PIL images, numpy arrays (uint8/uint16 RGB, grayscale or RGBA; floats as
                0..255) or tensors C×H×W in 0..255, of equal size.
            scale: run on the pair resized by this factor (0 < scale ≤ 1) and return the disparity resized
                back to the input resolution and multiplied by the inverse factor: for scenes whose disparities
                exceed :attr:`max_disparity`.
            max_disp: the largest disparity (px, at input resolution) expected in the scene; picks
                ``scale = min(1, max_disparity / max_disp)``. Give ``scale`` or ``max_disp``, not both.
            confidence: False drops the confidence map (``confidence`` is then None) and lets a backend skip
                computing it.
        Returns:
            :class:`StereoPrediction`: ``disparity`` float32 H×W (px of the input resolution), ``confidence``
            float32 H×W in [0, 1] or None.
        """
        return self.predict_batch([left], [right], scale=scale, max_disp=max_disp, confidence=confidence)[0]

    def predict_batch(
        self,
        lefts: Sequence[Any],
        rights: Sequence[Any],
        scale: float | None = None,
        max_disp: float | None = None,
        *,
        confidence: bool = True,
    ) -> list[StereoPrediction]:
        """Predict several pairs of one size together (arguments as for :meth:`predict`)."""
        from las2.inference.image_input import check_pair
        from las2.inference.scaling import resolve_scale, run_scaled

        factor = resolve_scale(scale, max_disp, self.max_disparity)
        if len(lefts) != len(rights):
            raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
        if not lefts:
            return []
        pairs: list[Pair] = []
        for left, right in zip(lefts, rights, strict=True):
            pair = (self.read_image(left), self.read_image(right))
            check_pair(*pair)
            pairs.append(pair)
        if any(p[0].shape != pairs[0][0].shape for p in pairs):
            raise InputError("predict_batch needs pairs of one size; call predict for each pair instead")
        run = partial(self.run_pairs, confidence=bool(confidence))
        results = run_scaled(run, pairs, factor) if factor != 1.0 else run(pairs)
        return results if confidence else [StereoPrediction(r.disparity, None) for r in results]
