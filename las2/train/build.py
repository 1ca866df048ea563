"""Build the network named in a :class:`las2.train.config.ModelSection`."""

from __future__ import annotations

import importlib
from typing import Any

import torch
from torch import nn

from las2.errors import CheckpointError, InputError
from las2.train.checkpoint import FORMAT, read_model_state
from las2.train.config import ModelSection, expand_path


def _is_train_checkpoint(path: str) -> bool:
    if not str(path).endswith((".pt", ".pth")):
        return False
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:
        return False
    return isinstance(obj, dict) and obj.get("format") == FORMAT


def _factory(spec: str) -> Any:
    module_name, sep, attr = spec.partition(":")
    if not sep:
        raise InputError(f"model.factory must look like 'package.module:callable' (got {spec!r})")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot import model.factory {spec!r}: {exc}") from None


def load_state_strict(model: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """``load_state_dict(strict=True)`` with a one-line :class:`CheckpointError` on mismatch."""
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0:3]
        raise CheckpointError(f"weights {source} do not fit {type(model).__name__}: {' '.join(first)}") from None


def shipped_or_path(weights: str | None, model_name: str) -> str | None:
    """``weights`` with ``~``/``$VAR`` expanded; ``shipped`` names the weights that ship with las2 for
    ``model_name`` (``las2/assets/``), so a preset can continue training the released model."""
    if weights is None or str(weights).lower() != "shipped":
        return expand_path(weights)
    from las2.models.pretrained import default_weights

    path = default_weights(model_name)
    if path is None:
        raise InputError(f"model.weights=shipped: no weights ship with las2 for {model_name!r}")
    return str(path)


def build_model(section: ModelSection) -> nn.Module:
    """Instantiate the model and load its initial weights.

    ``tiny`` → :class:`las2.train.tiny_model.TinyStereoNet`; ``factory`` → any callable; other names →
    :func:`las2.create_model` (which also handles ``init_from`` for LAS2-H and ImageNet ``backbone_weights``).
    ``weights`` may be a ``las2 train`` checkpoint, ``.safetensors``, an official ``.pth``, or ``shipped``
    (the weights in ``las2/assets/`` for ``name``). Returns the model on the CPU in train mode.
    """
    weights = shipped_or_path(section.weights, section.name)
    init_from = expand_path(section.init_from)
    train_ckpt = weights is not None and _is_train_checkpoint(weights)
    kwargs = dict(section.kwargs)
    if section.factory:
        model = _factory(section.factory)(**kwargs)
        registry = False
    elif section.name == "tiny":
        from las2.train.tiny_model import TinyStereoNet

        model = TinyStereoNet(**kwargs)
        registry = False
    else:
        from las2.models.registry import create_model

        if init_from:
            kwargs["init_from"] = init_from
        model = create_model(
            section.name,
            weights=None if train_ckpt else weights,
            backbone_weights=section.backbone_weights if weights is None else None,
            **kwargs,
        )
        registry = True
    if not isinstance(model, nn.Module):
        raise InputError(f"the model builder returned {type(model).__name__}, not a torch.nn.Module")
    if weights is not None and (train_ckpt or not registry):
        load_state_strict(model, read_model_state(weights), weights)
    return model.train()


def frozen_parameters(model: nn.Module, prefixes: list[str]) -> list[str]:
    """Names of parameters under any of the module-name ``prefixes`` (``fnet`` matches ``fnet.*``)."""
    names = [n for n, _ in model.named_parameters()]
    picked = [n for n in names if any(n == p or n.startswith(p + ".") for p in prefixes)]
    unknown = [p for p in prefixes if not any(n == p or n.startswith(p + ".") for n in names)]
    if unknown:
        raise InputError(
            f"model.freeze names no parameters for {unknown}; top-level modules: "
            f"{sorted({n.split('.')[0] for n in names})}"
        )
    return picked


def set_frozen(model: nn.Module, prefixes: list[str], frozen: bool) -> None:
    """Freeze (no gradient; BatchNorm/Dropout in eval mode) or unfreeze the modules under ``prefixes``.

    Top-level module names go through :func:`las2.models.shared_base.freeze_base` / ``unfreeze_base`` (which LAS2-H's
    ``train()`` honours); dotted prefixes (any architecture) are handled here.
    """
    chosen = set(frozen_parameters(model, prefixes))
    if all(isinstance(getattr(model, p, None), nn.Module) for p in prefixes):
        from las2.models.shared_base import freeze_base, unfreeze_base

        if frozen:
            freeze_base(model, tuple(prefixes))
        else:
            unfreeze_base(model, tuple(prefixes))
        return
    for name, p in model.named_parameters():
        if name in chosen:
            p.requires_grad_(not frozen)
    if frozen:
        for name, module in model.named_modules():
            if any(name == p or name.startswith(p + ".") for p in prefixes):
                module.eval()
