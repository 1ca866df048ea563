"""Stage-2 teacher: a frozen copy of the stage-1 network that sees the clean input.

Modes (the paper's ablation; ``fixed`` is the default):

- ``fixed``: the teacher keeps its initial weights for the whole stage.
- ``ema``: after every optimiser step, ``θ_T ← decay·θ_T + (1 − decay)·θ_S`` (buffers such as BatchNorm
  statistics are copied from the student).
- ``copy``: every ``copy_every`` steps the teacher becomes a hard copy of the student.

The teacher is always in eval mode (BatchNorm running statistics) and has no gradients.
"""

from __future__ import annotations

import torch
from torch import nn

from las2.train.ema import ema_update, frozen_copy


class Teacher:
    """Holds the teacher network and updates it after each student step."""

    def __init__(self, student: nn.Module, mode: str = "fixed", ema_decay: float = 0.999, copy_every: int = 1000):
        if mode not in ("fixed", "ema", "copy"):
            raise ValueError(f"unknown teacher mode {mode!r}")
        self.mode, self.ema_decay, self.copy_every = mode, float(ema_decay), int(copy_every)
        self.model = frozen_copy(student)

    @torch.no_grad()
    def update(self, student: nn.Module, step: int) -> None:
        """Call after optimiser step ``step`` (1-based count of steps done)."""
        if self.mode == "ema":
            ema_update(self.model, student, self.ema_decay)
        elif self.mode == "copy" and self.copy_every > 0 and step % self.copy_every == 0:
            self.model.load_state_dict(student.state_dict())

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.model.state_dict()

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.model.load_state_dict(state)
