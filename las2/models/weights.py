"""Reading checkpoints safely and loading them into LAS2 models.

Supported files: ``.safetensors``, and ``.pth``/``.pt``/``.bin`` holding a plain state dict, ``{"model": ...}``
or ``{"state_dict": ...}``, with or without a ``module.`` prefix on every key. ``.pth`` files are read with
``torch.load(weights_only=True)``: arbitrary pickled objects are never executed.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor, nn

from las2.errors import CheckpointError
from las2.models.records import checkpoint_identity, record_for_state


@dataclass
class LoadReport:
    """What :func:`load_weights` did: the file and the keys that did not match (empty when strict)."""

    source: str
    missing_keys: list[str] = field(default_factory=list)
    unexpected_keys: list[str] = field(default_factory=list)


def read_state_dict(path: str | Path) -> dict[str, Tensor]:
    """Read a checkpoint file into a flat ``{key: tensor}`` dict (unwrapped, ``module.`` stripped)."""
    path = Path(path)
    return normalize_state_dict(load_checkpoint_file(path), source=str(path))


def load_checkpoint_file(path: str | Path, what: str = "checkpoint") -> object:
    """The object stored in a ``.safetensors`` file or a ``torch.save`` file, read without running pickled code.

    safetensors files are recognised by their content (also when named ``.bin``/``.pth``); other files go through
    ``torch.load(weights_only=True)``. Anything unreadable raises :class:`CheckpointError` with one sentence saying
    what the file is (empty, truncated, an ONNX graph, pickled objects, ...); torch's loader text is not passed on.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} not found: {path}")
    kind = _sniff(path)
    try:
        if kind == "safetensors":
            from safetensors.torch import load_file

            return load_file(str(path))
        with warnings.catch_warnings():
            # torch's advice about pickle protocols other than 2: the load below either works or is refused
            # with las2's own sentence, so the advice adds nothing
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            return torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt file, pickled objects refused by weights_only, ...
        raise CheckpointError(f"cannot read {what} {path}: {_unreadable_reason(path, kind, exc)}") from None


def _sniff(path: Path) -> str:
    """``"safetensors"``, ``"zip"`` (torch.save's format), ``"pickle"`` (torch's legacy format), ``"empty"``,
    ``"onnx"`` (by suffix) or ``"unknown"``, from the first bytes of the file."""
    with open(path, "rb") as fh:
        head = fh.read(9)
    if not head:
        return "empty"
    if len(head) == 9 and head[8:9] == b"{" and 0 < int.from_bytes(head[:8], "little") < 100_000_000:
        return "safetensors"  # an 8-byte header length, then the JSON header
    if head.startswith(b"PK\x03\x04"):
        return "zip"
    if head.startswith(b"\x80"):
        return "pickle"
    if path.suffix.lower() == ".onnx":
        return "onnx"
    return "unknown"


def _unreadable_reason(path: Path, kind: str, exc: Exception) -> str:
    """One clause saying why a checkpoint could not be read (never torch's advice to disable safe loading)."""
    text = str(exc)
    if kind == "empty":
        return "the file is empty"
    if kind == "onnx":
        return "it is an ONNX graph, not a checkpoint (run ONNX graphs with --onnx)"
    if kind == "safetensors" or path.suffix.lower() == ".safetensors":
        return "it is not a complete safetensors file (truncated or corrupt)"
    if kind in ("zip", "pickle") and ("Unsupported global" in text or "Unsupported operand" in text):
        return (
            "it holds pickled Python objects besides tensors, which las2 never loads (unpickling can run code); "
            "re-save it as a plain state dict (torch.save(model.state_dict(), path)) or as .safetensors"
        )
    if kind in ("zip", "pickle"):
        return "the file is truncated or corrupt (re-download or re-save it)"
    return "it is neither a PyTorch checkpoint (torch.save) nor a safetensors file"


def normalize_state_dict(raw: object, source: str = "checkpoint") -> dict[str, Tensor]:
    """Unwrap ``{"model": sd}`` / ``{"state_dict": sd}`` and strip a ``module.`` prefix present on every key."""
    if isinstance(raw, dict):
        for wrapper in ("model", "state_dict", "model_state_dict"):
            inner = raw.get(wrapper)
            if isinstance(inner, dict) and inner and all(isinstance(k, str) for k in inner):
                raw = inner
                break
    if not isinstance(raw, dict) or not all(isinstance(v, Tensor) for v in raw.values()):
        raise CheckpointError(f"{source} does not hold a state dict of tensors")
    state = dict(raw)
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def describe_state_dict(state: dict[str, Tensor]) -> tuple[str, int]:
    """Name the LAS2 variant a state dict belongs to (by the model records' ``agg_blocks`` / ``iterative``).

    Returns (description such as ``"LAS2-M (30 aggregation blocks)"``, number of aggregation FasterNet blocks).
    """
    blocks, iterative = checkpoint_identity(state)
    record = record_for_state(state)
    if iterative:
        name = record.label if record is not None else "an unknown iterative LAS2 variant"
        return f"{name} (iterative, {blocks} aggregation blocks)", blocks
    if blocks == 0:
        return "not a LAS2 checkpoint (no aggregation blocks)", 0
    name = record.label if record is not None else "an unknown LAS2 variant"
    return f"{name} ({blocks} aggregation blocks)", blocks


def variant_of(state: dict[str, Tensor]) -> str | None:
    """Registry name (``las2-s``, ``las2-m``, ``las2-l`` or ``las2-h``) of the variant a state dict belongs to,
    or None when it is not a known LAS2 variant (see :func:`describe_state_dict`)."""
    record = record_for_state(state)
    return record.name if record is not None else None


def _variant_mismatch(model: nn.Module, model_name: str, state: dict[str, Tensor]) -> str | None:
    described, _ = describe_state_dict(state)
    expected, iterative_mine = checkpoint_identity(model.state_dict())
    theirs, iterative_theirs = checkpoint_identity(state)
    if theirs != expected:
        return f"checkpoint is {described}; {model_name} expects {expected}"
    if iterative_mine != iterative_theirs:
        tail = "the iterative GRU tail" if iterative_mine else "the feed-forward upsampling head"
        return f"checkpoint is {described}; {model_name} expects {tail}"
    return None


def load_weights(
    model: nn.Module,
    weights: str | Path | dict[str, Tensor],
    strict: bool = True,
    model_name: str | None = None,
) -> LoadReport:
    """Load a checkpoint (path or state dict) into ``model``.

    Raises :class:`CheckpointError` with one sentence naming both variants when the checkpoint is another LAS2
    variant, or listing missing / unexpected / mis-shaped keys when ``strict`` and they do not match.
    Floating-point tensors are cast to the model's dtype (fp16 checkpoints load into fp32 models).
    """
    model_name = model_name or getattr(getattr(model, "config", None), "name", type(model).__name__)
    if isinstance(weights, dict):
        state, source = normalize_state_dict(weights), "state dict"
    else:
        state, source = read_state_dict(weights), str(weights)
    mismatch = _variant_mismatch(model, model_name, state)
    if mismatch and strict:
        raise CheckpointError(mismatch)
    mine = model.state_dict()
    missing = sorted(set(mine) - set(state))
    unexpected = sorted(set(state) - set(mine))
    shapes = sorted(
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(mine[k].shape)}"
        for k in set(mine) & set(state)
        if state[k].shape != mine[k].shape
    )
    if strict and (missing or unexpected or shapes):
        parts = []
        for label, keys in (
            ("missing keys", missing),
            ("unexpected keys", unexpected),
            ("shape mismatches", shapes),
        ):
            if keys:
                shown = ", ".join(keys[:8]) + (f", ... ({len(keys)} in all)" if len(keys) > 8 else "")
                parts.append(f"{label}: {shown}")
        raise CheckpointError(f"{source} does not fit {model_name}: " + "; ".join(parts))
    usable = {k: v for k, v in state.items() if k in mine and v.shape == mine[k].shape}
    # load_state_dict copies each tensor into the existing parameter with Tensor.copy_, which casts the dtype
    # (fp16 checkpoints into fp32 models): no converted copy of the whole state dict is made.
    model.load_state_dict(usable, strict=strict)
    return LoadReport(source=source, missing_keys=missing, unexpected_keys=unexpected)


def convert_timm_fasternet(state: dict[str, Tensor]) -> dict[str, Tensor]:
    """Map a timm ``fasternet_t0`` classification state dict onto ``fnet.backbone.*`` keys.

    timm names stages ``stages.<i>.…``; its ``features_only`` wrapper (the official layout) flattens them to
    ``stages_<i>.…``. Head layers (``conv_head``, ``classifier``/``head``) have no counterpart and are dropped.
    """
    converted = {}
    for key, value in normalize_state_dict(state, "timm state dict").items():
        if not (key.startswith("patch_embed.") or key.startswith("stages.")):
            continue
        key = re.sub(r"^stages\.(\d+)\.", r"stages_\1.", key)
        converted[f"fnet.backbone.{key}"] = value
    return converted


def init_backbone_from_timm(model: nn.Module, weights: str | Path | dict[str, Tensor] | None = None) -> list[str]:
    """Initialise ``model.fnet.backbone`` with ImageNet FasterNet-T0 weights.

    ``weights`` may be a timm-layout state dict or file; when None, timm (optional dependency) is asked for its
    pretrained ``fasternet_t0`` (this downloads from the Hugging Face hub once). Returns the keys copied.
    Raises :class:`CheckpointError` if any backbone key is missing or mis-shaped.
    """
    if weights is None:
        try:
            import timm
        except ImportError as exc:
            raise CheckpointError("ImageNet initialisation needs timm: pip install 'las2[timm]'") from exc
        weights = timm.create_model("fasternet_t0", pretrained=True).state_dict()
    raw = read_state_dict(weights) if isinstance(weights, (str, Path)) else weights
    converted = convert_timm_fasternet(raw)
    target = {k: v for k, v in model.state_dict().items() if k.startswith("fnet.backbone.")}
    missing = sorted(set(target) - set(converted))
    bad = sorted(k for k in set(target) & set(converted) if converted[k].shape != target[k].shape)
    if missing or bad:
        raise CheckpointError(
            f"timm FasterNet-T0 weights do not fit the backbone: missing {missing[:5]}, mis-shaped {bad[:5]}"
        )
    model.load_state_dict({k: converted[k].to(target[k].dtype) for k in target}, strict=False)
    return sorted(target)
