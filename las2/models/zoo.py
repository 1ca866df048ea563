"""Registrations of the built-in models."""

from __future__ import annotations

from las2.models.las2 import LAS2, LAS2_L, LAS2_M, LAS2_S
from las2.models.registry import register_model


@register_model("las2-s", "LAS2-S: feed-forward, aggregation depths (1, 2, 4), 6.0 M parameters")
def las2_s() -> LAS2:
    return LAS2(LAS2_S)


@register_model("las2-m", "LAS2-M: feed-forward, aggregation depths (4, 8, 16), 10.4 M parameters")
def las2_m() -> LAS2:
    return LAS2(LAS2_M)


@register_model("las2-l", "LAS2-L: feed-forward, aggregation depths (8, 16, 32), MLP ratio 8, 27.1 M parameters")
def las2_l() -> LAS2:
    return LAS2(LAS2_L)


# LAS2-H (iterative) ----------------------------------------------------------------------------------
from pathlib import Path  # noqa: E402

from las2.models.shared_base import init_from_m  # noqa: E402
from las2.models.las2_h import LAS2_H as LAS2_H_CONFIG  # noqa: E402
from las2.models.las2_h import LAS2H  # noqa: E402


@register_model(
    "las2-h",
    "LAS2-H: iterative (selective GRU, 4 iterations by default) on M's aggregation, 11.6 M parameters",
)
def las2_h(iters: int = 4, init_from: str | Path | dict | None = None) -> LAS2H:
    """LAS2-H with ``iters`` default refinement steps (forward's ``iters=None`` uses it).

    ``init_from``: LAS2-M weights (path, ``"hf:…"`` or state dict) whose shared modules are copied in
    (:func:`las2.models.shared_base.init_from_m`); what was copied is in ``model.init_report`` (None otherwise).
    """
    model = LAS2H(LAS2_H_CONFIG, iters=iters)
    if init_from is not None:
        model.init_report = init_from_m(model, init_from)
    return model
