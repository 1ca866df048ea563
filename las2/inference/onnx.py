"""An exported LAS2 graph as a matcher: :class:`OnnxMatcher`, the onnxruntime twin of :class:`las2.StereoMatcher`.

It runs the predict pipeline of :class:`las2.inference.protocol.PairPipeline` and needs only numpy, onnxruntime and
Pillow at run time, not torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from las2.deploy.onnx import DYNAMIC_HEIGHT, DYNAMIC_WIDTH, open_graph
from las2.errors import InputError
from las2.inference.prediction import StereoPrediction
from las2.inference.protocol import PairPipeline


class OnnxMatcher(PairPipeline):
    """Disparity from rectified pairs through onnxruntime.

    Args:
        path: a graph written by :func:`las2.deploy.onnx.export_onnx` (``las2 export``).
        threads: onnxruntime intra-op threads (None: onnxruntime's default, all cores).
        providers: onnxruntime execution providers (default: CPU; e.g. ``["CUDAExecutionProvider",
            "CPUExecutionProvider"]`` with onnxruntime-gpu).

    :meth:`predict` pads the pair exactly as :class:`las2.inference.padding.InputPadder` does (replicated borders,
    centred, to a multiple of 32), runs the graph and crops back, so that its disparities match PyTorch's; sizes
    the graph cannot take that way are refused (a fixed graph of H×W serves images of H−31..H × W−31..W px).
    The graph computes the confidence either way.
    """

    def __init__(self, path: str | Path, threads: int | None = None, providers: list[str] | None = None) -> None:
        self.graph = open_graph(path, threads=threads, providers=providers)
        self.session = self.graph.session
        self.path = self.graph.path
        self.fixed_size = self.graph.fixed_size
        self.fixed_batch = self.graph.fixed_batch
        self.model_name = f"onnx:{self.path.name}"
        self.weights_description = f"embedded in {self.path}"

    def __repr__(self) -> str:
        size = "dynamic" if self.fixed_size is None else f"{self.fixed_size[0]}x{self.fixed_size[1]}"
        return f"OnnxMatcher({str(self.path)!r}, size={size})"

    def run(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw graph call: float32 B×3×H×W inputs (0..255) → (disparity, confidence) float32 B×1×H×W."""
        return self.graph.run(left, right)

    def _pads(self, height: int, width: int) -> tuple[int, int, int, int]:
        """(top, bottom, left, right) replicate padding for an input of height×width: exactly
        :class:`las2.inference.padding.InputPadder`'s, so that the graph sees what PyTorch sees. Sizes whose padded
        size the graph does not take (another fixed size, or under a dynamic graph's minimum) are refused, because
        any other padding changes the disparities (the aggregation attends along whole rows)."""
        from las2.inference.padding import InputPadder

        left, right, top, bottom = InputPadder(height, width).pads
        padded = (height + top + bottom, width + left + right)
        if self.fixed_size is None:
            if padded[0] < DYNAMIC_HEIGHT[0] or padded[1] < DYNAMIC_WIDTH[0]:
                raise InputError(
                    f"the image ({height}×{width}) pads to {padded[0]}×{padded[1]}, under this dynamic graph's "
                    f"minimum {DYNAMIC_HEIGHT[0]}×{DYNAMIC_WIDTH[0]}; run it with PyTorch (drop --onnx) instead"
                )
            return top, bottom, left, right
        if padded != self.fixed_size:
            target_h, target_w = self.fixed_size
            raise InputError(
                f"the graph has a fixed input of {target_h}×{target_w} and serves images of "
                f"{target_h - 31}..{target_h}×{target_w - 31}..{target_w} px exactly; this {height}×{width} pair "
                f"needs a {padded[0]}×{padded[1]} graph (las2 export --height {padded[0]} --width {padded[1]}) "
                "or a --dynamic one"
            )
        return top, bottom, left, right

    def run_pairs(self, pairs: list[tuple[np.ndarray, np.ndarray]], confidence: bool) -> list[StereoPrediction]:
        """Pad each pair, run the graph on it, crop back (one pair per call: fixed graphs take batch 1)."""
        return [self._run_pair(left, right) for left, right in pairs]

    def _run_pair(self, left_rgb: np.ndarray, right_rgb: np.ndarray) -> StereoPrediction:
        height, width = left_rgb.shape[:2]
        top, bottom, pad_l, pad_r = self._pads(height, width)

        def prepare(rgb: np.ndarray) -> Any:
            padded = np.pad(rgb, ((top, bottom), (pad_l, pad_r), (0, 0)), mode="edge")
            return padded.transpose(2, 0, 1)[None].astype(np.float32)

        disparity, confidence = self.run(prepare(left_rgb), prepare(right_rgb))
        crop = (0, 0, slice(top, top + height), slice(pad_l, pad_l + width))
        return StereoPrediction(
            disparity=np.ascontiguousarray(disparity[crop], dtype=np.float32),
            confidence=np.ascontiguousarray(confidence[crop], dtype=np.float32),
        )
