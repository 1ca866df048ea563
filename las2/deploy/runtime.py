"""Run-time settings for inference: threads, mixed precision, ``torch.compile`` and GPU fp32 precision.

- :func:`set_threads`: intra-op threads (``torch.set_num_threads``); on a CPU shared with other work, use at
  most the number of physical cores you own.
- :func:`autocast`: ``torch.autocast`` for ``"bf16"`` (CPU or CUDA) or ``"fp16"`` (CUDA); ``None`` is fp32.
  LAS2's softmaxes and the context upsampling run in float32 under autocast (autocast's own policy plus the
  explicit ``.float()`` before upsampling), so the disparity output is float32.
- :func:`compile_model`: ``torch.compile`` of ``forward`` and ``infer`` (inductor; needs a C++ compiler on the
  CPU, Triton on CUDA; where compiling fails it warns once and runs uncompiled).
- :func:`strict_fp32`: IEEE fp32 convolutions and matmuls on CUDA (no TF32), required for 1e-4 px parity with
  the CPU on Ampere and newer GPUs.
- :func:`bound_heap`: glibc allocator thresholds for inference processes: less resident memory at no measured
  speed cost. :class:`las2.StereoMatcher` sets them for a LAS2 network on the CPU
  (:func:`bound_heap_for_model`, unless built with ``heap="system"``); :func:`compact_heap` lowers the mmap
  threshold for a call that creates lasting state (the first inference at a size) in such a process.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

from las2.errors import InputError

AMP_DTYPES = ("bf16", "fp16")


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op thread count (None: leave it) and return the count in effect."""
    import torch

    if threads is not None:
        if int(threads) < 1:
            raise InputError(f"threads must be at least 1, got {threads}")
        torch.set_num_threads(int(threads))
    return torch.get_num_threads()


def amp_dtype(amp: Any) -> Any:
    """``None``/``"none"``/``"fp32"`` → None (no autocast); ``"bf16"``/``"bfloat16"``, ``"fp16"``/``"float16"``
    → the torch dtype; a torch dtype is returned as is. Anything else is an :class:`InputError`."""
    import torch

    if amp in (None, "", "none", "fp32"):
        return None
    if not isinstance(amp, str):
        return amp
    table = {"fp16": torch.float16, "float16": torch.float16, "bf16": torch.bfloat16, "bfloat16": torch.bfloat16}
    if amp.lower() not in table:
        raise InputError(f"amp dtype must be fp16 or bf16, got {amp!r}")
    return table[amp.lower()]


def autocast(device: str, amp: str | None) -> contextlib.AbstractContextManager[Any]:
    """Context manager for mixed-precision inference on ``device`` ("cpu", "cuda", "cuda:1", ...).

    Args:
        amp: None (fp32, no autocast), "bf16" or "fp16" (fp16 only on CUDA: CPU fp16 convolutions are slow).
    """
    import torch

    if amp is None or amp == "none":
        return contextlib.nullcontext()
    if amp not in AMP_DTYPES:
        raise InputError(f"amp must be one of {AMP_DTYPES} or None, got {amp!r}")
    device_type = str(device).split(":")[0]
    if amp == "fp16" and device_type == "cpu":
        raise InputError("fp16 autocast is for CUDA; on the CPU use bf16")
    return torch.autocast(device_type=device_type, dtype=amp_dtype(amp))


class CompileFallbackWarning(UserWarning):
    """``torch.compile`` could not compile the model (e.g. no C++ compiler on the CPU): it runs uncompiled."""


class CompiledModel:
    """``model`` with ``forward`` and ``infer`` compiled by ``torch.compile`` (compiled lazily on first call).

    Calls and ``infer`` have the model's own signature and outputs. Compilation takes tens of seconds to
    minutes and recompiles for every new input size (``dynamic=True`` avoids most of that, at some speed
    cost). With ``fallback`` (default), a compilation failure (``torch._dynamo.exc.BackendCompilerFailed``, e.g.
    no working C++ compiler on the CPU) issues one :class:`CompileFallbackWarning` and the model runs
    uncompiled from then on; any other error, including one raised while the compiled code runs, propagates.
    """

    def __init__(self, model: Any, mode: str | None = None, dynamic: bool | None = None, fallback: bool = True) -> None:
        import torch

        self.model = model
        self.fallback = fallback
        self.compiled = True  # False once a compilation failed and the model runs uncompiled
        self._forward = torch.compile(model, mode=mode, dynamic=dynamic)
        self._infer = torch.compile(model.infer, mode=mode, dynamic=dynamic) if hasattr(model, "infer") else None

    def _run(self, compiled: Any, eager: Any, args: Any, kwargs: Any) -> Any:
        if not self.compiled:
            return eager(*args, **kwargs)
        from torch._dynamo.exc import BackendCompilerFailed

        try:
            return compiled(*args, **kwargs)
        except BackendCompilerFailed as exc:
            if not self.fallback:
                raise
            import warnings

            self.compiled = False
            reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            warnings.warn(
                f"torch.compile failed, running {type(self.model).__name__} uncompiled: {reason}",
                CompileFallbackWarning,
                stacklevel=3,
            )
            return eager(*args, **kwargs)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._run(self._forward, self.model, args, kwargs)

    def infer(self, *args: Any, **kwargs: Any) -> Any:
        if self._infer is None:
            raise AttributeError(f"{type(self.model).__name__} has no infer method")
        return self._run(self._infer, self.model.infer, args, kwargs)

    def eval(self) -> CompiledModel:
        self.model.eval()
        return self

    def to(self, *args: Any, **kwargs: Any) -> CompiledModel:
        self.model.to(*args, **kwargs)
        return self


def compile_model(
    model: Any, mode: str | None = None, dynamic: bool | None = None, fallback: bool = True
) -> CompiledModel:
    """Wrap ``model`` so that its forward pass and ``infer`` run through ``torch.compile``.

    Args:
        mode: ``torch.compile`` mode (None, "reduce-overhead", "max-autotune").
        dynamic: passed to ``torch.compile``.
        fallback: on a compilation failure, warn once (:class:`CompileFallbackWarning`) and run uncompiled
            instead of raising.
    """
    return CompiledModel(model, mode=mode, dynamic=dynamic, fallback=fallback)


def strict_fp32() -> None:
    """Disable TF32 for CUDA convolutions and matmuls (process-wide), as the parity tolerances assume."""
    import torch

    torch.backends.cuda.matmul.fp32_precision = "ieee"
    torch.backends.cudnn.conv.fp32_precision = "ieee"


HEAP_MMAP_THRESHOLD = 32 << 20
"""Bytes from which :func:`bound_heap` has glibc map blocks on their own (returned to the system when freed):
glibc's largest adaptive threshold, fixed from the start. Every intermediate of a LAS2 inference at KITTI size
below it is reused from the heap instead of being mapped and faulted in again on every call."""
HEAP_TRIM_THRESHOLD = 128 << 20
"""Free bytes at the heap's top above which :func:`bound_heap` has glibc give them back (LAS2-S/M/L)."""
HEAP_TRIM_THRESHOLD_ITERATIVE = 512 << 20
"""The trim threshold :func:`bound_heap_for_model` gives LAS2-H, whose iterations free several hundred MB at the
heap's top on every call: with a lower one glibc returns them and faults them in again on the next call."""
HEAP_COMPACT_MMAP_THRESHOLD = 256 << 10
"""Bytes from which :func:`compact_heap` has glibc map blocks on their own while it is active."""
HEAP_POLICIES = ("bounded", "system")
"""What :class:`las2.StereoMatcher` does with glibc's allocator on the CPU (its ``heap`` argument): ``bounded``
(:func:`bound_heap_for_model`, and :func:`compact_heap` around its first call at each size) or ``system``
(glibc's own, adaptive thresholds)."""
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>
# (mallopt, mmap threshold, trim threshold) once bound_heap() has set them
_bounded_heap: tuple[Any, int, int] | None = None
_compact_lock = threading.Lock()
_compact_depth = 0  # compact_heap blocks open now


def bound_heap(mmap_threshold: int = HEAP_MMAP_THRESHOLD, trim_threshold: int = HEAP_TRIM_THRESHOLD) -> bool:
    """Fix glibc's allocator thresholds for this process (``mallopt``): blocks of at least ``mmap_threshold``
    bytes are mapped on their own and go back to the system when freed, and free memory at the heap's top
    above ``trim_threshold`` is returned.

    By default glibc starts mapping blocks from 128 KB and raises that threshold to the size of each larger block
    freed (up to 32 MB), and its trim threshold with it; the first inference's intermediates are mapped, then
    land in a heap that fragments and keeps its peak resident. Fixed, and with :func:`compact_heap` around the
    first call (which :class:`las2.StereoMatcher` adds in a bounded process), the lasting objects of the first
    call pack at the bottom of the heap and later calls reuse the same blocks: a lower peak, flat over many
    calls, and no page faults per call (``docs/deployment.md`` has the figures). A low mmap threshold keeps
    the heap smaller still but maps, unmaps and faults in every intermediate above it on every call.
    Process-wide: call it once, early, in a process that runs inference (:class:`las2.StereoMatcher` does for a
    LAS2 network on the CPU, :func:`bound_heap_for_model`).
    Returns False and changes nothing where the C library is not glibc or the environment already sets allocator
    options (``MALLOC_*`` or a ``malloc`` entry in ``GLIBC_TUNABLES``): the user's settings win.
    """
    import ctypes
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return False
    if any(name.startswith("MALLOC_") for name in os.environ) or "malloc" in os.environ.get("GLIBC_TUNABLES", ""):
        return False
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 (glibc only: musl and others have no such symbol)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    if not (mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold)) and mallopt(_M_TRIM_THRESHOLD, int(trim_threshold))):
        return False
    global _bounded_heap
    _bounded_heap = (mallopt, int(mmap_threshold), int(trim_threshold))
    return True


def heap_thresholds_for(model: Any) -> tuple[int, int]:
    """(mmap threshold, trim threshold) in bytes that :func:`bound_heap_for_model` sets for ``model``:
    :data:`HEAP_MMAP_THRESHOLD` and :data:`HEAP_TRIM_THRESHOLD`, or :data:`HEAP_TRIM_THRESHOLD_ITERATIVE` for
    LAS2-H (also inside wrappers)."""
    from las2.models.records import is_iterative

    trim = HEAP_TRIM_THRESHOLD_ITERATIVE if is_iterative(model) else HEAP_TRIM_THRESHOLD
    return HEAP_MMAP_THRESHOLD, trim


def bound_heap_for_model(model: Any) -> bool:
    """:func:`bound_heap` at ``model``'s thresholds (:func:`heap_thresholds_for`) for a process that runs it on
    the CPU. The bound is process-wide and never drops below one this process already set: after a LAS2-H
    matcher, a LAS2-S matcher keeps H's higher trim threshold. Returns whether the thresholds are set (False
    where :func:`bound_heap` changes nothing)."""
    mmap_threshold, trim_threshold = heap_thresholds_for(model)
    if _bounded_heap is not None:
        mmap_threshold, trim_threshold = max(mmap_threshold, _bounded_heap[1]), max(trim_threshold, _bounded_heap[2])
    return bound_heap(mmap_threshold=mmap_threshold, trim_threshold=trim_threshold)


def heap_bound() -> tuple[int, int] | None:
    """(mmap threshold, trim threshold) in bytes that :func:`bound_heap` set in this process, or None."""
    return None if _bounded_heap is None else _bounded_heap[1:]


def check_heap_policy(heap: str) -> str:
    """``heap`` if it is one of :data:`HEAP_POLICIES`, else :class:`~las2.errors.InputError`."""
    if heap not in HEAP_POLICIES:
        raise InputError(f"heap must be one of {list(HEAP_POLICIES)}, got {heap!r}")
    return heap


@contextlib.contextmanager
def compact_heap(mmap_threshold: int = HEAP_COMPACT_MMAP_THRESHOLD) -> Iterator[None]:
    """Lower glibc's mmap threshold to ``mmap_threshold`` bytes for the block inside, in a process whose heap
    :func:`bound_heap` bounded (elsewhere: nothing changes).

    For a call that creates long-lived state while it allocates and frees large intermediates: the first
    inference at an input size, when oneDNN generates and caches its primitives and packs weights. Without
    it those small lasting objects land between the intermediates' freed blocks and hold the whole span
    resident afterwards; inside it, intermediates from ``mmap_threshold`` up are mapped on their own and
    unmapped when freed, so the lasting objects pack at the bottom of the heap. Later calls of the same size
    create nothing new and run with the bound threshold (a lower one throughout costs page faults on every
    call). :class:`las2.StereoMatcher` uses it for its first CPU call at each size; the first call takes a little
    longer, later calls are unchanged.
    Process-wide while inside (other threads' allocations are mapped too); overlapping blocks, nested or in
    several threads, restore the bound when the last one ends.
    """
    global _compact_depth
    bounded = _bounded_heap
    if bounded is None:
        yield
        return
    mallopt, bound = bounded[:2]
    with _compact_lock:  # overlapping blocks (nested, or in several threads): the bound returns after the last
        _compact_depth += 1
        mallopt(_M_MMAP_THRESHOLD, min(int(mmap_threshold), bound))
    try:
        yield
    finally:
        with _compact_lock:
            _compact_depth -= 1
            if _compact_depth == 0:
                mallopt(_M_MMAP_THRESHOLD, bound)
