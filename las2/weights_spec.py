"""What a weights argument means, read in one place (the API, every command, the matcher factory)."""

from __future__ import annotations

from pathlib import Path


def weights_spec(weights: str | Path | None) -> str | Path | None:
    """A weights argument as the API takes it: ``"random"`` / ``"none"`` / None → None (random initialisation);
    anything else (``"default"``, a path, an ``hf:`` spec) unchanged. The one reading of those words."""
    if weights is None or (isinstance(weights, str) and weights.strip().lower() in ("random", "none")):
        return None
    return weights
