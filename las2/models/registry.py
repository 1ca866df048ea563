"""Model registry: ``las2.create_model("las2-m", weights=...)`` in the style of timm.

The records (:mod:`las2.models.records`) live with the models; this module builds a model from its record and
loads its weights.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from torch import nn

from las2.models.records import (
    ModelRecord,
    all_records,
    canonical_name,
    get_record,
    is_iterative,
    register,
)

__all__ = [
    "ModelRecord",
    "canonical_name",
    "create_model",
    "get_record",
    "is_iterative",
    "list_models",
    "model_description",
    "register",
    "register_model",
]


def register_model(name: str, description: str = "") -> Callable[[Callable[..., nn.Module]], Callable[..., nn.Module]]:
    """Decorator registering a builder ``fn(**kwargs) -> nn.Module`` under ``name`` (a minimal record)."""

    def decorator(fn: Callable[..., nn.Module]) -> Callable[..., nn.Module]:
        register(ModelRecord(name=canonical_name(name), build=fn, description=description))
        return fn

    return decorator


def list_models(tags: bool = False) -> list[str]:
    """Names accepted by :func:`create_model`; with ``tags`` also the ``<name>.shipped`` / ``<name>.official``
    names of the weights the records name (:func:`las2.models.records.tagged_names`)."""
    names = [record.name for record in all_records()]
    if tags:
        from las2.models.records import tagged_names

        names += tagged_names()
    return names


def model_description(name: str) -> str:
    record = get_record(name)
    return record.description if record is not None else ""


def create_model(
    name: str,
    weights: str | Path | dict | None = None,
    *,
    backbone_weights: str | Path | dict | None = None,
    strict: bool = True,
    init_from: str | Path | dict | None = None,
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
        init_from: for a model whose record names ``init_from`` (LAS2-H: LAS2-M), that model's weights (path,
            ``"hf:…"`` or state dict); the shared modules are copied in
            (:func:`las2.models.shared_base.init_from_m`) and what was copied is in ``model.init_report``.
        **kwargs: passed to the builder (e.g. ``iters`` for LAS2-H).
    Returns:
        The model in eval mode, on the CPU, fp32.
    """
    from las2.models.records import split_tag

    name, tag = split_tag(name)
    record = get_record(name)
    if record is not None and tag is not None:
        from las2.errors import InputError
        from las2.models.pretrained import default_weights
        from las2.models.records import tag_weights

        if weights is not None:
            raise InputError(f"{record.name}.{tag} names its weights; drop the weights argument")
        spec = tag_weights(record, tag)
        weights = default_weights(record.name) if spec == "default" else spec
        if weights is None:
            raise InputError(f"no trained weights ship with las2 for {record.name}")
    if record is None:
        from las2.errors import InputError

        raise InputError(f"unknown model {name!r}; choose one of: {', '.join(list_models())}")
    model = record.build(**kwargs)
    if init_from is not None:
        if record.init_from is None:
            from las2.errors import InputError

            raise InputError(f"{record.name} has no init_from (no other model's weights initialise it)")
        from las2.models.shared_base import init_from_m

        model.init_report = init_from_m(model, init_from)
    if weights is not None:
        from las2.models.hub import resolve_weights
        from las2.models.weights import load_weights

        source = weights if isinstance(weights, dict) else resolve_weights(weights)
        load_weights(model, source, strict=strict, model_name=record.name)
    elif backbone_weights is not None:
        from las2.models.weights import init_backbone_from_timm

        init_backbone_from_timm(model, None if backbone_weights == "timm" else backbone_weights)
    return model.eval()
