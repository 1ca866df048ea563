"""Model registry: ``las2.create_model("las2-m", weights=...)`` in the style of timm."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from torch import nn

_REGISTRY: dict[str, Callable[..., nn.Module]] = {}
_DESCRIPTIONS: dict[str, str] = {}


def canonical_name(name: str) -> str:
    """``"LAS2_M"``, ``"las2m"`` and ``"las2-m"`` all mean ``"las2-m"``."""
    key = name.strip().lower().replace("_", "-")
    if key.startswith("las2") and not key.startswith("las2-") and len(key) > 4:
        key = "las2-" + key[4:]
    return key


def register_model(name: str, description: str = "") -> Callable[[Callable[..., nn.Module]], Callable[..., nn.Module]]:
    """Decorator registering a builder ``fn(**kwargs) -> nn.Module`` under ``name``."""

    def decorator(fn: Callable[..., nn.Module]) -> Callable[..., nn.Module]:
        _REGISTRY[canonical_name(name)] = fn
        _DESCRIPTIONS[canonical_name(name)] = description
        return fn

    return decorator


def _ensure_builtin() -> None:
    import las2.models.zoo  # noqa: F401  (registers the built-in models)


def list_models() -> list[str]:
    """Names accepted by :func:`create_model`."""
    _ensure_builtin()
    return sorted(_REGISTRY)


def model_description(name: str) -> str:
    _ensure_builtin()
    return _DESCRIPTIONS.get(canonical_name(name), "")


def create_model(
    name: str,
    weights: str | Path | dict | None = None,
    *,
    backbone_weights: str | Path | dict | None = None,
    strict: bool = True,
    **kwargs: Any,
) -> nn.Module:
    """Build a registered model, optionally loading weights.

    Args:
        name: ``las2-s``, ``las2-m``, ``las2-l`` or ``las2-h`` (see :func:`list_models`).
        weights: None (random initialisation), a checkpoint path (``.safetensors`` or ``.pth``), a state dict,
            or ``"hf:<repo>/<file>"`` to fetch from the Hugging Face hub (needs ``huggingface_hub``).
        backbone_weights: ImageNet initialisation of the FasterNet-T0 encoder: ``"timm"`` (timm's pretrained
            ``fasternet_t0``, optional dependency) or a timm-layout state dict / file. Ignored when ``weights``
            is given.
        strict: require every key to match (default).
        **kwargs: passed to the builder (e.g. ``init_from`` for LAS2-H).
    Returns:
        The model in eval mode, on the CPU, fp32.
    """
    _ensure_builtin()
    key = canonical_name(name)
    if key not in _REGISTRY:
        from las2.errors import InputError

        raise InputError(f"unknown model {name!r}; choose one of: {', '.join(sorted(_REGISTRY))}")
    model = _REGISTRY[key](**kwargs)
    if weights is not None:
        from las2.models.hub import resolve_weights
        from las2.models.weights import load_weights

        source = weights if isinstance(weights, dict) else resolve_weights(weights)
        load_weights(model, source, strict=strict, model_name=key)
    elif backbone_weights is not None:
        from las2.models.weights import init_backbone_from_timm

        init_backbone_from_timm(model, None if backbone_weights == "timm" else backbone_weights)
    return model.eval()
