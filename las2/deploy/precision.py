"""Inference precision: ``"fp32"`` (default) or ``"bf16"``, and the check that the CPU can run bf16 fast.

``bf16`` is a weight transform of the one model, not a second network:

- with the optimised inference copy (``StereoMatcher(..., optimize=True, precision="bf16")``, ``las2 ...
  --optimize --precision bf16``), :func:`las2.deploy.inference.optimize_for_inference` casts every weight to
  bfloat16 once and runs convolutions and GEMMs in bfloat16 (oneDNN's AMX / AVX-512-BF16 kernels),
  channels-last; the input normalisation, the soft-argmax, the confidence and the context upsampling stay
  float32, and the disparity output is float32;
- with the original model (no ``optimize``) it is ``torch.autocast`` to bfloat16 (weights stay float32 and are
  cast per operation; slower than the cast copy on the CPU).

Accuracy (shipped LAS2-S, the four ``real-mix`` pairs, against fp32): EPE 1.1757 against 1.1754 px, bad-2
8.153 against 8.146 % (``las2 eval --dataset real-mix --root DATA --optimize --precision bf16``); see
docs/deployment.md.

CPUs without native bf16 instructions (AMX-BF16 or AVX512-BF16; oneDNN would emulate them, slower than
fp32) fall back to fp32 with one :class:`PrecisionFallbackWarning`; so does training's ``amp: bf16``
(:func:`resolve_training_amp`). ``int8`` is not offered: onnxruntime's
static int8 quantisation was measured and did not pay (docs/deployment.md).
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

from las2.errors import InputError

PRECISIONS = ("fp32", "bf16", "fp16")
"""Inference precisions: fp32; bf16 (bfloat16 weights on the optimised CPU copy, else autocast); fp16 (autocast,
for CUDA)."""

# CPU flags (Linux /proc/cpuinfo names) of instructions that run bfloat16 products natively.
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


class PrecisionFallbackWarning(UserWarning):
    """The requested precision cannot run fast here; inference (or training) runs in fp32 instead."""


def check_precision(precision: str | None) -> str:
    """``None`` → ``"fp32"``; a name in :data:`PRECISIONS` is returned; anything else is an :class:`InputError`."""
    if precision is None:
        return "fp32"
    text = str(precision).lower()
    if text not in PRECISIONS:
        hint = " (int8 is not offered: it did not pay on the CPU, see docs/deployment.md)" if text == "int8" else ""
        raise InputError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}{hint}")
    return text


@functools.lru_cache(maxsize=1)
def precision_from_amp(amp: str | None, precision: str | None, flag: str = "amp=") -> str:
    """The precision asked for by the deprecated ``amp`` spelling and/or ``precision`` (one name).

    ``amp`` (``None``/``"none"``, ``"bf16"``, ``"fp16"``) warns once that it is deprecated; given together with a
    ``precision`` other than fp32 the two must agree.
    """
    precision = check_precision(precision)
    if amp is None or str(amp).lower() == "none":
        return precision
    wanted = check_precision(amp)
    replacement = "--precision" if flag.startswith("--") else "precision="
    warnings.warn(
        f"{flag} is deprecated and will be removed in the next release; use {replacement}{wanted}",
        FutureWarning,
        stacklevel=3,
    )
    if precision not in ("fp32", wanted):
        raise InputError(f"precision {precision!r} and amp {amp!r} contradict each other; give one of them")
    return wanted


def cpu_flags(path: str = "/proc/cpuinfo") -> frozenset[str]:
    """The instruction-set flags of the first CPU listed in ``path`` (empty where it cannot be read)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return frozenset(value.split())
    return frozenset()


@functools.cache
def onednn_bf16_available() -> bool:
    """Whether oneDNN runs bfloat16 primitives on this CPU at all (AVX-512 BW/VL/DQ, AVX-NE-CONVERT or newer; not
    on an AVX2-only CPU, where creating a bf16 primitive or reordering a bf16 weight fails). Native speed needs
    more: :func:`cpu_bf16_support`."""
    import torch

    return torch.backends.mkldnn.is_available() and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def cpu_bf16_support() -> tuple[bool, str]:
    """(whether bf16 inference runs natively on this CPU, a one-line description of why or why not)."""
    import torch

    if not torch.backends.mkldnn.is_available():
        return False, "this torch build has no oneDNN (mkldnn) backend"
    if not onednn_bf16_available():
        return False, "oneDNN reports no bf16 support on this CPU"
    flags = cpu_flags()
    found = [f for f in NATIVE_BF16_FLAGS if f in flags]
    if found:
        return True, "native bf16 instructions: " + ", ".join(found)
    if not flags:
        return False, "the CPU's instruction flags cannot be read, so native bf16 is not assumed"
    return False, "this CPU has neither AMX-BF16 nor AVX512-BF16 (oneDNN would emulate bf16, slower than fp32)"


def _bf16_falls_back(device: str, message: str, warn: bool) -> bool:
    """Whether bf16 asked for on ``device`` runs in fp32 instead (a CPU without native bf16); if ``warn``, one
    :class:`PrecisionFallbackWarning` with ``message`` followed by the reason. CUDA devices keep bf16."""
    if str(device).split(":")[0] != "cpu":
        return False
    native, reason = cpu_bf16_support()
    if native:
        return False
    if warn:
        warnings.warn(f"{message}: {reason}", PrecisionFallbackWarning, stacklevel=3)
    return True


def resolve_precision(precision: str | None, device: str = "cpu") -> str:
    """The precision inference will use: ``precision``, or ``"fp32"`` with one warning where bf16 is not native.

    Args:
        precision: ``"fp32"``, ``"bf16"`` or None (fp32).
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"``; CUDA devices take bf16 as asked.
    """
    precision = check_precision(precision)
    if precision == "bf16" and _bf16_falls_back(device, "precision bf16 falls back to fp32", warn=True):
        return "fp32"
    return precision


def resolve_training_amp(amp: str, device: str = "cpu", warn: bool = True) -> str:
    """The autocast mode a training run uses: ``amp``, or ``"none"`` (fp32) where ``amp`` is ``"bf16"`` on a CPU
    without native bf16 (:func:`cpu_bf16_support`), with one :class:`PrecisionFallbackWarning` if ``warn``.

    There bf16 autocast is emulated and far slower than fp32 (``python benchmarks/train_step.py --variants fp32
    bf16`` measures it). CUDA devices and the other modes are returned as given.
    """
    if amp == "bf16" and _bf16_falls_back(device, "amp bf16 falls back to fp32 for training", warn):
        return "none"
    return amp


def emulated_bf16_note(
    precision: str = "bf16",
    what: str = "bf16 here runs without native instructions (the las2 commands and API use fp32)",
) -> str | None:
    """A one-line note for tools that run ``precision`` directly (benchmarks, without :func:`resolve_precision`):
    ``note: <reason>; <what>`` for bf16 where the CPU has no native bf16; None otherwise."""
    if precision != "bf16":
        return None
    native, reason = cpu_bf16_support()
    if native:
        return None
    return f"note: {reason}; {what}"
