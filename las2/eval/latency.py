"""The latency protocol behind ``las2 bench``.

One forward pass of batch 1 at a fixed size (384×1248 by default, the KITTI size padded to /32) on random
0–255 inputs, in inference mode, with:

- warm-up runs (not timed), then timed runs; defaults 50 / 100 on CUDA and 3 / 10 on the CPU;
- CUDA: the device is synchronised before each run and each run is timed with CUDA events around the
  forward call (then synchronised again), so the time is the full GPU latency of one frame; CPU: wall clock
  (``time.perf_counter``) around the forward call;
- fp32 unless ``amp_dtype`` asks for autocast (fp16 or bf16); eager unless ``compile=True``;
- statistics over the timed runs: median, mean, p90, min, max, std (ms) and fps = 1000 / median;
- peak memory: on CUDA ``torch.cuda.max_memory_allocated`` over the warm-up and timed runs (weights and
  inputs included; the allocation before the runs is reported as ``memory_before_mb``). On the CPU the
  peak resident set size: ``getrusage``'s high-water mark is process-wide and never goes down, so on Linux
  the kernel's high-water mark (``VmHWM``) is reset through ``/proc/self/clear_refs`` after the model is built
  and read after the runs; ``peak_rss_delta_mb`` (peak minus RSS before the runs) is the working memory of
  inference. Where the reset is unavailable the lifetime peak is reported and ``rss_peak_scope`` says so.
  Freed heap memory stays resident, so a model timed after another in the same process starts from a
  higher RSS: :func:`measure_latency_subprocess` (what ``las2 bench`` uses by default) times each model in
  a fresh Python process, so that neither memory nor allocator or thread-pool state carries over.

Random inputs are fine for timing: the network's cost does not depend on image content.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from las2.errors import InputError, Las2Error

DEFAULT_SIZE = (384, 1248)
SIZE_PRESETS = {"384x1248": (384, 1248), "480x640": (480, 640)}
DEFAULT_RUNS = {"cuda": (50, 100), "cpu": (3, 10)}


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``"HxW"`` (e.g. ``384x1248``) into (height, width)."""
    try:
        h, w = (int(v) for v in text.lower().replace("×", "x").split("x"))
    except ValueError:
        raise InputError(f"size must look like HEIGHTxWIDTH (e.g. 384x1248), got {text!r}") from None
    if h <= 0 or w <= 0:
        raise InputError(f"size must be positive, got {text!r}")
    return h, w


def cpu_name() -> str:
    """The CPU model name (from /proc/cpuinfo on Linux) and its logical core count."""
    name = ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{name or platform.processor() or platform.machine()} ({os.cpu_count()} logical cores)"


def _rss_mb(field: str) -> float | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux ≥ 4.0); False where not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return _rss_mb("VmHWM") is not None
    except OSError:
        return False


def _lifetime_peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if platform.system() == "Darwin" else peak / 1024.0


def _stats(times_ms: list[float]) -> dict[str, float]:
    arr = np.asarray(times_ms, dtype=np.float64)
    return {
        "median": float(np.median(arr)),
        "mean": float(arr.mean()),
        "p90": float(np.percentile(arr, 90)),
        "min": float(arr.min()),
        "max": float(arr.max()),
        "std": float(statistics.pstdev(times_ms)) if len(times_ms) > 1 else 0.0,
    }


def measure_latency(
    model: Any,
    height: int = DEFAULT_SIZE[0],
    width: int = DEFAULT_SIZE[1],
    device: str = "cpu",
    warmup: int | None = None,
    runs: int | None = None,
    threads: int | None = None,
    amp_dtype: Any = None,
    compile: bool = False,
    *,
    optimize: bool = False,
    precision: str = "fp32",
    weights: str | None = None,
    batch_size: int = 1,
    seed: int = 0,
) -> dict[str, Any]:
    """Time ``model`` under the latency protocol and return a JSON-ready dict.

    ``model``: a model name (``las2-s`` … ``las2-h`` through ``las2.create_model``, or ``sgbm``) or an
    ``nn.Module`` called as ``model(left, right, test_mode=True)`` on float B×3×H×W tensors in 0..255.
    ``threads`` sets ``torch.set_num_threads`` (and OpenCV's for SGBM). Returns keys ``model``, ``height``,
    ``width``, ``batch``, ``device``, ``device_name``, ``threads``, ``amp``, ``compile``, ``optimize``
    (:func:`las2.deploy.inference.optimize_for_inference` applied), ``precision`` (``"bf16"``: the optimised
    copy's weights cast to bfloat16, or bf16 autocast without ``optimize``), ``warmup``, ``runs``,
    ``timing``, ``latency_ms`` (median/mean/p90/min/max/std), ``fps``, memory fields and ``times_ms``.
    """
    import torch

    from las2.devices import resolve_torch_device
    from las2.inference.classical import is_classical

    dev = resolve_torch_device(device, allowed=("cpu", "cuda"))
    default_warmup, default_runs = DEFAULT_RUNS["cuda" if dev.type == "cuda" else "cpu"]
    warmup = default_warmup if warmup is None else int(warmup)
    runs = default_runs if runs is None else int(runs)
    if warmup < 0 or runs < 1:
        raise InputError(f"need warmup >= 0 and runs >= 1, got warmup={warmup}, runs={runs}")
    if threads is not None:
        if threads < 1:
            raise InputError(f"threads must be >= 1, got {threads}")
        torch.set_num_threads(int(threads))
    if is_classical(model):
        return _measure_classical(model, height, width, warmup, runs, threads, seed)

    if height % 32 or width % 32:
        raise InputError(f"LAS2 models need a size that is a multiple of 32, got {height}x{width}")
    from las2.deploy.precision import check_precision
    from las2.deploy.runtime import amp_dtype as to_amp_dtype

    dtype = to_amp_dtype(amp_dtype)
    precision = check_precision(precision)
    if precision == "bf16" and not optimize:
        if dtype not in (None, torch.bfloat16):
            raise InputError("--precision bf16 and --amp fp16 contradict each other; give one of them")
        dtype = torch.bfloat16  # the original model's bf16 path is autocast
    from las2.inference.matchers import build_matcher

    if isinstance(model, str):
        from las2.models.registry import canonical_name

        name = canonical_name(model)  # the name `las2 eval` writes, so that `las2 report` can match them
    else:
        name = getattr(model, "name", None) or type(model).__name__
    # the same factory as `las2 predict` and `las2 eval`: the model, its fast path (optimize) and compile
    matcher = build_matcher(
        name if isinstance(model, str) else model,
        weights=weights,
        device=str(dev),
        optimize=optimize,
        precision=precision,
        compile=compile,
    )
    net = matcher.runner
    params = matcher.parameter_count
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    gen = torch.Generator().manual_seed(seed)
    left = (torch.rand(batch_size, 3, height, width, generator=gen) * 255).to(dev)
    right = (torch.rand(batch_size, 3, height, width, generator=gen) * 255).to(dev)

    from las2.deploy.runtime import autocast

    amp_name = {torch.float16: "fp16", torch.bfloat16: "bf16"}.get(dtype) or matcher.amp

    def forward() -> Any:
        with autocast(str(dev), amp_name):
            return net(left, right, test_mode=True)

    result: dict[str, Any] = {
        "model": name,
        "params": int(params),
        "height": height,
        "width": width,
        "batch": batch_size,
        "device": str(dev),
        "device_name": torch.cuda.get_device_name(dev) if dev.type == "cuda" else cpu_name(),
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
        "amp": {None: "none", torch.float16: "fp16", torch.bfloat16: "bf16"}.get(dtype, str(dtype)),
        "compile": bool(compile),
        "optimize": bool(optimize),
        "precision": precision,
        "warmup": warmup,
        "runs": runs,
        "torch_version": torch.__version__,
    }
    times: list[float] = []
    with torch.inference_mode():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats(dev)
            before = torch.cuda.memory_allocated(dev)
            for _ in range(warmup):
                forward()
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            for _ in range(runs):
                torch.cuda.synchronize(dev)
                start.record()
                forward()
                end.record()
                torch.cuda.synchronize(dev)
                times.append(float(start.elapsed_time(end)))
            result.update(
                timing="cuda-events",
                cudnn_benchmark=True,
                memory_before_mb=before / 2**20,
                peak_memory_mb=torch.cuda.max_memory_allocated(dev) / 2**20,
            )
        else:
            mem = _CpuPeak()
            for _ in range(warmup):
                forward()
            for _ in range(runs):
                t0 = time.perf_counter()
                forward()
                times.append(1000.0 * (time.perf_counter() - t0))
            result.update(timing="perf_counter", **mem.finish())
    result["latency_ms"] = _stats(times)
    result["fps"] = 1000.0 / result["latency_ms"]["median"] * batch_size
    result["times_ms"] = times
    return result


class _CpuPeak:
    """Peak resident memory between construction and :meth:`finish` (see the module docstring)."""

    def __init__(self) -> None:
        self.scoped = _reset_peak_rss()
        self.before = _rss_mb("VmRSS")

    def finish(self) -> dict[str, Any]:
        if self.scoped:
            peak = _rss_mb("VmHWM")
            scope = "runs (VmHWM reset after model load)"
        else:
            peak = _lifetime_peak_rss_mb()
            scope = "process lifetime (ru_maxrss)"
        out: dict[str, Any] = {"peak_rss_mb": peak, "rss_peak_scope": scope}
        if self.before is not None and peak is not None:
            out["rss_before_mb"] = self.before
            out["peak_rss_delta_mb"] = max(peak - self.before, 0.0)
        return out


def _measure_classical(
    model: str, height: int, width: int, warmup: int, runs: int, threads: int | None, seed: int
) -> dict[str, Any]:
    from las2.inference.classical import build_classical

    matcher = build_classical(model, threads=threads)
    cv = matcher._cv
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = np.roll(left, -16, axis=1)
    mem = _CpuPeak()
    for _ in range(warmup):
        matcher.predict(left, right)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        matcher.predict(left, right)
        times.append(1000.0 * (time.perf_counter() - t0))
    result: dict[str, Any] = {
        "model": "sgbm",
        "params": 0,
        "height": height,
        "width": width,
        "batch": 1,
        "device": "cpu",
        "device_name": cpu_name(),
        "threads": int(cv.getNumThreads()),
        "amp": "none",
        "compile": False,
        "warmup": warmup,
        "runs": runs,
        "opencv_version": cv.__version__,
        "sgbm": repr(matcher),
        "timing": "perf_counter",
        **mem.finish(),
    }
    result["latency_ms"] = _stats(times)
    result["fps"] = 1000.0 / result["latency_ms"]["median"]
    result["times_ms"] = times
    return result


def measure_latency_subprocess(model: str, **kwargs: Any) -> dict[str, Any]:
    """:func:`measure_latency` of a model given by name, run in a fresh Python process (see the module doc).

    ``kwargs`` are those of :func:`measure_latency` (JSON-serialisable values). A user error in the child
    (bad size, unknown model, no CUDA) is raised here as :class:`InputError` with the child's message.
    """
    payload = json.dumps({"model": model, **kwargs})
    proc = subprocess.run(
        [sys.executable, "-m", "las2.eval.latency", payload], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines()
        errors = [ln for ln in lines if ln.startswith("las2: error: ")]
        if errors:
            raise InputError(errors[-1][len("las2: error: ") :])
        tail = "\n".join(lines[-5:]) or f"exit status {proc.returncode}"
        raise RuntimeError(f"benchmark of {model} failed in its subprocess:\n{tail}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["isolated"] = True
    return result


def _main(argv: Sequence[str]) -> int:
    """Child entry point: ``python -m las2.eval.latency '<json kwargs>'`` prints the result as one JSON line."""
    try:
        result = measure_latency(**json.loads(argv[0]))
    except Las2Error as exc:
        print(f"las2: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
