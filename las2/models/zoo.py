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


@register_model(
    "las2-l", "LAS2-L: feed-forward, aggregation depths (8, 16, 32), MLP ratio 8, 27.1 M parameters"
)
def las2_l() -> LAS2:
    return LAS2(LAS2_L)
