"""One-cycle learning-rate schedule as a pure function of the step (so resuming is exact)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class OneCycleSchedule:
    """Learning rate for optimiser step ``s`` (0-based) of ``total`` steps.

    Warm-up over the first ``pct_start × total`` steps from ``peak / div_factor`` to ``peak``, then anneal to
    ``peak / div_factor / final_div_factor`` at the last step, linearly or with a half cosine. This is the
    two-phase one-cycle policy without momentum cycling.
    """

    peak: float
    total: int
    pct_start: float = 0.01
    div_factor: float = 25.0
    final_div_factor: float = 1e4
    anneal: str = "linear"

    def lr(self, step: int) -> float:
        start = self.peak / self.div_factor
        end = start / self.final_div_factor
        warm = self.pct_start * self.total
        if step < warm:
            return self._interp(start, self.peak, step / warm)
        span = max(self.total - 1 - warm, 1.0)
        return self._interp(self.peak, end, min(max((step - warm) / span, 0.0), 1.0))

    def _interp(self, a: float, b: float, t: float) -> float:
        if self.anneal == "cos":
            return b + (a - b) * (1.0 + math.cos(math.pi * t)) / 2.0
        return a + (b - a) * t

    def apply(self, optimizer, step: int) -> float:  # noqa: ANN001 - torch.optim.Optimizer
        """Set every parameter group's learning rate for ``step``; returns it."""
        lr = self.lr(step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        return lr

    def state_dict(self) -> dict[str, float | int | str]:
        return {
            "peak": self.peak,
            "total": self.total,
            "pct_start": self.pct_start,
            "div_factor": self.div_factor,
            "final_div_factor": self.final_div_factor,
            "anneal": self.anneal,
        }
