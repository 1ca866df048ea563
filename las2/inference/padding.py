"""Padding a stereo pair to the size the models take (multiples of 32) and cropping results back.

One rule for every path (PyTorch models, the ONNX runtime, SGBM does not need it): replicated borders, the
padding split as evenly as possible with the smaller half on the left/top, as the official evaluation does.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class InputPadder:
    """Replicate-pads images to multiples of ``divis_by`` and crops results back.

    ``pads`` is ``(left, right, top, bottom)`` in pixels, the order :func:`torch.nn.functional.pad` takes.
    :meth:`pad` / :meth:`unpad` work on B×C×H×W tensors; :meth:`pad_array` on H×W×C numpy images. :meth:`unpad`
    crops the last two axes, so it also crops B×1×H×W results and H×W numpy maps.
    """

    def __init__(self, height: int, width: int, divis_by: int = 32) -> None:
        pad_h = (-height) % divis_by
        pad_w = (-width) % divis_by
        self.height, self.width = height, width
        self.pads = (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2)  # left, right, top, bottom

    @property
    def padded_size(self) -> tuple[int, int]:
        """(height, width) after padding, px."""
        left, right, top, bottom = self.pads
        return self.height + top + bottom, self.width + left + right

    def pad(self, *tensors: Any) -> list[Any]:
        """B×C×H×W tensors → B×C×H'×W' with replicated borders."""
        import torch.nn.functional as F

        if not any(self.pads):
            return list(tensors)
        return [F.pad(t, self.pads, mode="replicate") for t in tensors]

    def pad_array(self, image: np.ndarray) -> np.ndarray:
        """H×W or H×W×C numpy image → H'×W'(×C) with replicated borders (the same pixels as :meth:`pad`)."""
        left, right, top, bottom = self.pads
        widths = ((top, bottom), (left, right)) + ((0, 0),) * (image.ndim - 2)
        return np.pad(image, widths, mode="edge")

    def unpad(self, tensor: Any) -> Any:
        """Crop the last two axes (…×H'×W', tensor or array) back to …×H×W."""
        left, _, top, _ = self.pads
        return tensor[..., top : top + self.height, left : left + self.width]
