"""Progress bar, ``metrics.jsonl`` and optional TensorBoard logging (main process only).

``metrics.jsonl`` gets one JSON object per logged step (``step`` = optimiser steps done, ``loss`` and its
parts, ``lr``, ``grad_norm``, ``epe``, ``steps_per_s``) and one per validation (``"val": {...}``). TensorBoard
needs the optional ``tensorboard`` package (extra ``las2[train]``); without it scalars still go to
``metrics.jsonl`` and a note is printed once.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np


class Monitor:
    """Logging sink for one run. All methods are no-ops when ``enabled`` is False (non-main ranks)."""

    def __init__(
        self,
        out_dir: Path,
        *,
        enabled: bool,
        total_steps: int,
        start_step: int,
        tensorboard: bool,
        progress: bool,
        log: Any = None,
    ) -> None:
        self.enabled = enabled
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self.writer = None
        self.bar = None
        self._jsonl = None
        if not enabled:
            return
        out_dir.mkdir(parents=True, exist_ok=True)
        self._jsonl = open(out_dir / "metrics.jsonl", "a", encoding="utf-8")  # noqa: SIM115
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.writer = SummaryWriter(str(out_dir / "tensorboard"))
            except (ImportError, ModuleNotFoundError):
                self.log(
                    "las2 train: tensorboard is not installed (pip install 'las2[train]'); "
                    "scalars go to metrics.jsonl only"
                )
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total_steps, initial=start_step, desc="train", unit="step", dynamic_ncols=True)

    def step(self, step: int, scalars: dict[str, float], write: bool) -> None:
        """Advance the bar to ``step``; with ``write`` also record ``scalars`` (jsonl + TensorBoard)."""
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(step - self.bar.n)
            self.bar.set_postfix(loss=f"{scalars.get('loss', float('nan')):.4f}", lr=f"{scalars.get('lr', 0):.2e}")
        if write:
            self._write({"step": step, **scalars})
            if self.writer is not None:
                for key, value in scalars.items():
                    if isinstance(value, int | float) and math.isfinite(value):
                        self.writer.add_scalar(f"train/{key}", value, step)

    def validation(self, step: int, results: dict[str, dict[str, float]]) -> None:
        if not self.enabled:
            return
        self._write({"step": step, "val": results})
        summary = ", ".join(f"{ds}: " + " ".join(f"{k}={v:.3f}" for k, v in m.items()) for ds, m in results.items())
        self.log(f"step {step} validation — {summary}")
        if self.writer is not None:
            for ds, metrics in results.items():
                for key, value in metrics.items():
                    if math.isfinite(value):
                        self.writer.add_scalar(f"val/{ds}/{key}", value, step)

    def images(self, step: int, images: dict[str, np.ndarray]) -> None:
        """``images``: name → uint8 H×W×3 (colour-coded disparities, error maps)."""
        if not self.enabled or self.writer is None:
            return
        for name, img in images.items():
            self.writer.add_image(name, img, step, dataformats="HWC")

    def message(self, text: str) -> None:
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            self.log(text)

    def _write(self, record: dict[str, Any]) -> None:
        assert self._jsonl is not None
        self._jsonl.write(json.dumps(record) + "\n")
        self._jsonl.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
        if self._jsonl is not None:
            self._jsonl.close()
        self.bar = self.writer = self._jsonl = None
