"""The model interface the trainer relies on, so the recipe applies to any stereo network.

A trainable model is a ``torch.nn.Module`` called with keyword flags:

``model(left, right, test_mode=False)``
    ``left``, ``right``: float32 B×3×H×W RGB in 0..255 (H and W multiples of 32; the model normalises
    internally). Returns a **list** of B×1×H×W disparities in full-resolution pixels (positive, left view,
    left pixel x matches right pixel x − d). Index 0 is the final prediction. LAS2-S/M/L return
    ``[disp_up, disp_bilinear]``; LAS2-H returns ``[up_N, …, up_1, init_bilinear]`` (index 0 = last
    iteration, the last entry = the initial estimate).

``model(left, right, test_mode=True)``
    Returns the final B×1×H×W disparity (a tensor, not a list). Used by validation and pseudo-labelling.

``model(left, right, kd_mode=True)`` *(optional; needed by stage 2 only)*
    Returns ``(predictions, features_left, features_right)``: the list above plus two lists of feature maps
    (B×C_l×H_l×W_l each; LAS2: ``[p2 40ch 1/4, p3 80ch 1/8, p4 160ch 1/16, c5 320ch 1/32]``). The teacher
    and the student must return the same shapes (they are copies of one architecture).

A model may set the attribute ``iterative = True`` to ask for the sequence loss (as LAS2-H does through its
output count: with ``loss.type: auto`` a list of more than two predictions selects the sequence loss).

:class:`las2.train.tiny_model.TinyStereoNet` is a small second architecture that follows this interface; the
tests train it through all three stages to show the recipe is not tied to LAS2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from las2.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    import torch


@dataclass
class ModelOutput:
    """What one forward pass of a trainable model produced.

    ``predictions``: list of B×1×H×W disparities in px, index 0 = final.
    ``features_left`` / ``features_right``: lists of B×C×h×w maps, or None when not requested.
    """

    predictions: list[torch.Tensor]
    features_left: list[torch.Tensor] | None = None
    features_right: list[torch.Tensor] | None = None


def run_model(
    model: torch.nn.Module, left: torch.Tensor, right: torch.Tensor, *, features: bool = False
) -> ModelOutput:
    """Call ``model`` in training mode and check that it honours the interface.

    ``left``, ``right``: float B×3×H×W in 0..255. With ``features=True`` the model is called with
    ``kd_mode=True`` and must return ``(predictions, features_left, features_right)``.
    Raises :class:`InputError` with a clear message when the model returns something else.
    """
    import torch

    name = type(model).__name__
    if features:
        out = model(left, right, kd_mode=True)
        if not (isinstance(out, tuple | list) and len(out) == 3):
            raise InputError(f"{name}(…, kd_mode=True) must return (predictions, features_left, features_right)")
        preds, fl, fr = out
        fl, fr = list(fl), list(fr)
        if len(fl) != len(fr) or not fl:
            raise InputError(f"{name}: kd_mode feature lists must be non-empty and of equal length")
    else:
        preds = model(left, right, test_mode=False)
        fl = fr = None
    if isinstance(preds, torch.Tensor):
        preds = [preds]
    preds = list(preds)
    b, _, h, w = left.shape
    for i, p in enumerate(preds):
        if not isinstance(p, torch.Tensor) or tuple(p.shape) != (b, 1, h, w):
            shape = tuple(p.shape) if isinstance(p, torch.Tensor) else type(p).__name__
            raise InputError(f"{name}: prediction {i} has shape {shape}, expected {(b, 1, h, w)} (full resolution)")
    return ModelOutput(preds, fl, fr)
