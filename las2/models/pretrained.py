"""Weights that ship inside the las2 package (``las2/assets/``)."""

from __future__ import annotations

from pathlib import Path

from las2.models.records import all_records

ASSETS = Path(__file__).resolve().parent.parent / "assets"

SHIPPED: dict[str, str] = {r.name: r.shipped_file for r in all_records() if r.shipped_file is not None}
"""``{model name: file under las2/assets/}``, from the model records' ``shipped_file`` (LAS2-S:
docs/model-card-las2-s.md)."""


def default_weights(model_name: str) -> Path | None:
    """Path of the shipped weights for ``model_name``, or None when none ship."""
    name = SHIPPED.get(model_name)
    if name is None:
        return None
    path = ASSETS / name
    return path if path.is_file() else None


def default_model() -> str:
    """The model ``las2 demo`` and ``las2 predict`` use when none is named: one with shipped weights, else las2-m."""
    for model_name in SHIPPED:
        if default_weights(model_name) is not None:
            return model_name
    return "las2-m"
