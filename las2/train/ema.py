"""Exponential moving averages of a network's weights.

:func:`ema_update` is the update both averages use: the stage-2 ``ema`` teacher (:mod:`las2.train.teacher`) and
the optional weight average of the student that any stage can keep (``ema.decay`` in the config,
:class:`ModelEma`), which is often a better release than the last weights (timm's ``ModelEma``).
"""

from __future__ import annotations

import copy

import torch
from torch import nn


def frozen_copy(model: nn.Module) -> nn.Module:
    """A deep copy of ``model`` in eval mode whose parameters need no gradient (a teacher, a weight average)."""
    copied = copy.deepcopy(model).eval()
    for param in copied.parameters():
        param.requires_grad_(False)
    return copied


@torch.no_grad()
def ema_update(average: nn.Module, source: nn.Module, decay: float) -> None:
    """``θ_avg ← decay·θ_avg + (1 − decay)·θ_src`` for every parameter; buffers (BatchNorm statistics) are copied
    from ``source``. Both modules must have the same parameter and buffer names."""
    src_params = dict(source.named_parameters())
    for name, param in average.named_parameters():
        param.lerp_(src_params[name].detach().to(param.dtype), 1.0 - decay)
    src_buffers = dict(source.named_buffers())
    for name, buffer in average.named_buffers():
        if name in src_buffers:
            buffer.copy_(src_buffers[name])


class ModelEma:
    """A frozen copy of ``model`` whose weights follow the exponential moving average of ``model``'s.

    Call :meth:`update` after every optimiser step. ``decay`` in (0, 1): the average spans about
    ``1 / (1 − decay)`` steps (0.999: the last ~1000). It starts from ``model``'s current weights, so when
    training continues from released weights it starts there. ``state_dict`` has ``model``'s keys.
    """

    def __init__(self, model: nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"EMA decay must be in (0, 1), got {decay}")
        self.decay = float(decay)
        self.model = frozen_copy(model)

    def update(self, model: nn.Module) -> None:
        ema_update(self.model, model, self.decay)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.model.state_dict()

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.model.load_state_dict(state)
