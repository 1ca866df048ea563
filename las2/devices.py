"""Which torch device a ``device`` argument means: one resolver for the API, every command, bench and training."""

from __future__ import annotations

from typing import Any

from las2.errors import InputError


def resolve_device(device: str | None) -> str:
    """``None``/``"auto"`` → ``"cuda"`` when available, else ``"cpu"``; ``"cpu"``, ``"cuda"``, ``"cuda:N"`` and
    ``"mps"`` are checked to exist. Anything else is an :class:`InputError`."""
    import re

    import torch

    if device in (None, "auto"):
        return "cuda" if torch.cuda.is_available() else "cpu"
    text = str(device).strip().lower()
    match = re.fullmatch(r"(cpu|cuda|mps)(?::(\d+))?", text)
    if match is None or (match.group(2) is not None and match.group(1) != "cuda"):
        raise InputError(f"unknown device {device!r}; use cpu, cuda, cuda:N, mps or auto")
    kind, index = match.group(1), match.group(2)
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise InputError(f"device {device!r} requested but CUDA is not available")
        if index is not None and int(index) >= torch.cuda.device_count():
            raise InputError(f"device {device!r} requested but only {torch.cuda.device_count()} CUDA device(s) exist")
    if kind == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise InputError(f"device {device!r} requested but Apple MPS is not available")
    return text


def resolve_torch_device(
    device: str | None, local_rank: int | None = None, allowed: tuple[str, ...] | None = None
) -> Any:
    """:func:`resolve_device` as a ``torch.device``. With ``local_rank`` a bare ``cuda`` becomes
    ``cuda:local_rank`` (one GPU per distributed process). ``allowed`` restricts the device types (e.g.
    ``("cpu", "cuda")`` for ``las2 bench``)."""
    import torch

    text = resolve_device(device)
    kind = text.split(":")[0]
    if allowed is not None and kind not in allowed:
        raise InputError(f"supported devices here: {', '.join(allowed)}; got {device!r}")
    if text == "cuda" and local_rank is not None:
        text = f"cuda:{local_rank}"
    return torch.device(text)
