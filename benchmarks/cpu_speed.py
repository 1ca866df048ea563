"""CPU latency of LAS2 inference: eager baseline vs each inference optimisation, and peak memory.

Protocol: batch 1, fp32, 384×1248 (default), ``torch.set_num_threads(THREADS)`` (default 2), random 0–255
inputs (the cost does not depend on image content; ``--uint8``: as uint8 images, the form ``StereoMatcher`` and
``las2 predict`` pass 8-bit images in), random weights. Every variant is warmed up, then timed in
``--rounds`` rounds of ``--runs`` runs; the rounds interleave the variants so that background load hits all of
them alike. Reported: the median of the per-round medians and the overall minimum (ms). ``--heap bounded`` runs
the process with the heap ``StereoMatcher`` sets on the CPU (:func:`las2.deploy.runtime.bound_heap_for_model`, the
warm-up compacted); the default, ``system``, keeps glibc's own thresholds, whose page faults on every call are
part of the timings.

Peak memory (``--memory``): for each model, a fresh Python process imports las2 (baseline RSS, torch not yet
loaded), imports torch, builds the model (and the optimised copy, in place), runs inference twice and reports
the kernel's peak RSS (VmHWM) minus the baseline; also minus the RSS after ``import torch``.

Usage::

    python benchmarks/cpu_speed.py                      # S, M, L (and H when registered), all variants
    python benchmarks/cpu_speed.py --models s --rounds 5 --variants eager optimized onnxruntime
    python benchmarks/cpu_speed.py --models s m h --variants optimized conv_floor --heap bounded
    python benchmarks/cpu_speed.py --memory --models s m
    python benchmarks/cpu_speed.py --memory --models s --weights las2/assets/las2_s.safetensors
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

_OFF: dict[str, Any] = dict(
    fold_bn=False,
    gemm_blocks=False,
    fast_norm=False,
    gemm_1x1=False,
    channels_last=False,
    fast_correlation=None,
    fast_upsample=False,
    phase_deconv=False,
    fast_h=False,
)  # reuse_buffers stays on: it only matters together with gemm_blocks


def _defaults() -> dict[str, Any]:
    """The default (all on) value of each option that ``_OFF`` switches off."""
    from las2.deploy.inference import InferenceOptions

    defaults = InferenceOptions()
    return {name: getattr(defaults, name) for name in _OFF}


_ALL: dict[str, Any] = _defaults()


def _compile_options() -> dict[str, Any]:
    """The fields of ``las2.deploy.inference.COMPILE_OPTIONS`` that differ from the defaults."""
    from dataclasses import asdict

    from las2.deploy.inference import COMPILE_OPTIONS, InferenceOptions

    defaults = asdict(InferenceOptions())
    return {k: v for k, v in asdict(COMPILE_OPTIONS).items() if v != defaults[k]}


def _cumulative(*names: str) -> dict[str, Any]:
    options = dict(_OFF)
    for n in names:
        options[n] = "band" if n == "fast_correlation" else True
    return options


_STEPS = (
    "fold_bn",
    "channels_last",
    "gemm_blocks",
    "fast_norm",
    "gemm_1x1",
    "fast_correlation",
    "fast_upsample",
)

# name → (description, options for optimize_for_inference; None: not an InferenceModel). The "+" rows are
# cumulative (each adds one change to the row above); the rows after "optimized" are ablations of it.
VARIANTS: dict[str, tuple[str, dict[str, Any] | None]] = {
    "eager": ("original model, torch.no_grad", None),
    "inference_mode": ("original model, torch.inference_mode", None),
    **{step: (f"+ {step}", _cumulative(*_STEPS[: i + 1])) for i, step in enumerate(_STEPS[:-1])},
    "optimized": ("+ fast_upsample (all optimisations)", dict(_ALL)),
    "optimized_nchw": ("all but channels_last", {**_ALL, "channels_last": False}),
    "no_gemm_blocks": ("all but gemm_blocks", {**_ALL, "gemm_blocks": False}),
    "no_reuse_buffers": ("all but the reused GEMM workspace", {**_ALL, "reuse_buffers": False}),
    "no_inplace_residual": ("all but the in-place residual sums", {**_ALL, "inplace_residual": False}),
    "no_gemm_1x1": ("all but gemm_1x1", {**_ALL, "gemm_1x1": False}),
    "no_fast_norm": ("all but fast_norm", {**_ALL, "fast_norm": False}),
    "phase_deconv": ("all + the opt-in phase_deconv", {**_ALL, "phase_deconv": True}),
    "corr_inplace": ("all, in-place correlation instead of band", {**_ALL, "fast_correlation": "inplace"}),
    "no_fast_h": ("all but the LAS2-H fast pass (H: its own forward)", {**_ALL, "fast_h": False}),
    "batch_views": ("all + both views through the feature net as one batch", {**_ALL, "batch_views": True}),
    "eager_bf16": ("original model, bf16 autocast (precision='bf16' without optimize)", None),
    "optimized_bf16": ("all optimisations, bf16 weights (precision='bf16')", {**_ALL, "precision": "bf16"}),
    "bf16_no_onednn_fusion": (
        "bf16 fast path with the GEMM blocks and separate activations instead of oneDNN fused epilogues",
        {**_ALL, "precision": "bf16", "onednn_fusion": False},
    ),
    "compiled": (
        "torch.compile of the fp32 fast path without GEMM blocks (inductor fuses the elementwise work)",
        {**_ALL, **_compile_options()},
    ),
    "compiled_bf16": (
        "torch.compile of the bf16 fast path without GEMM blocks (inductor fuses the elementwise work)",
        {**_ALL, **_compile_options(), "precision": "bf16"},
    ),
    "conv_floor": ("pure 3x3 convolutions with the model's conv/GEMM MACs, fp32", None),
    "conv_floor_bf16": ("pure 3x3 convolutions with the model's conv/GEMM MACs, bf16", None),
    "onnxruntime": ("onnxruntime 2 threads, fp32 graph of las2 export", None),
    "onnxruntime_own_ops": ("onnxruntime 2 threads, the model's own operations (graph_ops=False)", None),
}
ONNX_EXPORTER = "auto"  # set from --onnx-exporter
UINT8_INPUTS = False  # set from --uint8
DEFAULT_VARIANTS = [
    "eager",
    "inference_mode",
    *_STEPS[:-1],
    "optimized",
    "optimized_nchw",
    "no_gemm_blocks",
    "onnxruntime",
]


def model_name(short: str) -> str:
    return short if short.startswith("las2-") else f"las2-{short}"


def build_runner(variant: str, model: Any, height: int, width: int, threads: int, tmp: Path) -> Callable[[], Any]:
    """A zero-argument callable running one inference of ``variant``."""
    import torch

    left = torch.rand(1, 3, height, width) * 255
    right = torch.rand(1, 3, height, width) * 255
    if UINT8_INPUTS:  # what StereoMatcher and las2 predict pass for 8-bit images
        left, right = left.to(torch.uint8), right.to(torch.uint8)
    if variant == "eager":

        def run_eager() -> Any:
            with torch.no_grad():
                return model(left, right, test_mode=True)

        return run_eager
    if variant == "inference_mode":

        def run_inference_mode() -> Any:
            with torch.inference_mode():
                return model(left, right, test_mode=True)

        return run_inference_mode
    if variant == "eager_bf16":

        def run_autocast() -> Any:
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
                return model(left, right, test_mode=True)

        return run_autocast
    if variant.startswith("conv_floor"):
        return conv_floor_runner(model, height, width, torch.bfloat16 if variant.endswith("bf16") else torch.float32)
    if variant in ("onnxruntime", "onnxruntime_own_ops"):
        from las2.deploy.onnx import export_onnx
        from las2.inference.onnx import OnnxMatcher

        path = export_onnx(
            model,
            tmp / f"{id(model)}-{variant}.onnx",
            height,
            width,
            exporter=ONNX_EXPORTER,
            graph_ops=variant == "onnxruntime",
        )
        session = OnnxMatcher(path, threads=threads)
        left_np, right_np = left.float().numpy(), right.float().numpy()
        return lambda: session.run(left_np, right_np)
    from las2.deploy.inference import optimize_for_inference

    fast = optimize_for_inference(model, **(VARIANTS[variant][1] or {}))
    if variant.startswith("compiled"):
        fast = torch.compile(fast)  # compiled on the first (warm-up) call

    def run_fast() -> Any:
        with torch.inference_mode():
            return fast(left, right)

    return run_fast


def model_macs(model: Any, height: int, width: int) -> int:
    """Multiply-accumulates of the model's convolutions (incl. transposed and 1×1) at height×width, batch 1."""
    import torch
    from torch import nn

    total = [0]

    def hook(module: Any, inputs: Any, output: Any) -> None:
        k = module.kernel_size[0] * module.kernel_size[1]
        if isinstance(module, nn.ConvTranspose2d):
            total[0] += inputs[0].numel() * module.out_channels // module.groups * k
        else:
            total[0] += output.numel() * module.in_channels // module.groups * k

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    try:
        with torch.inference_mode():
            model(torch.rand(1, 3, height, width) * 255, torch.rand(1, 3, height, width) * 255, test_mode=True)
    finally:
        for h in handles:
            h.remove()
    return total[0]


FLOOR_CHANNELS = 128
FLOOR_CHANNEL_STEP = 8  # the last convolution's output channels are a multiple of this (the AVX2 vector width)


def floor_convolutions(macs: int, height: int, width: int) -> list[int]:
    """Output channels of the floor's 3×3 convolutions (128 input channels at 1/4 resolution): full 128→128
    convolutions, then one narrower convolution for the rest, so that together they have the model's MACs
    (to within a ``FLOOR_CHANNEL_STEP``-channel step of the last one)."""
    per_channel = (height // 4) * (width // 4) * FLOOR_CHANNELS * 9
    channels = max(FLOOR_CHANNEL_STEP, round(macs / per_channel / FLOOR_CHANNEL_STEP) * FLOOR_CHANNEL_STEP)
    full, rest = divmod(channels, FLOOR_CHANNELS)
    return [FLOOR_CHANNELS] * full + ([rest] if rest else [])


def conv_floor_runner(model: Any, height: int, width: int, dtype: Any) -> Callable[[], Any]:
    """A pure convolution workload with the model's MACs: 3×3 convolutions from 128 channels at 1/4
    resolution, channels-last (:func:`floor_convolutions`)."""
    import torch
    import torch.nn.functional as F

    macs = model_macs(model, height, width)
    x = torch.randn(1, FLOOR_CHANNELS, height // 4, width // 4, dtype=dtype).contiguous(
        memory_format=torch.channels_last
    )
    outputs = floor_convolutions(macs, height, width)
    weights = {
        out: torch.randn(out, FLOOR_CHANNELS, 3, 3, dtype=dtype).contiguous(memory_format=torch.channels_last)
        for out in set(outputs)
    }
    floor_macs = sum(outputs) * x.shape[2] * x.shape[3] * FLOOR_CHANNELS * 9
    print(
        f"  conv floor: model {macs / 1e9:.2f} GMAC, floor {floor_macs / 1e9:.2f} GMAC "
        f"({len(outputs)} 3x3 convolutions, 128 -> {'/'.join(map(str, outputs))} channels)",
        flush=True,
    )

    def run_floor() -> Any:
        with torch.inference_mode():
            for out in outputs:
                y = F.conv2d(x, weights[out], padding=1)
        return y

    return run_floor


def time_variants(
    name: str,
    variants: list[str],
    height: int,
    width: int,
    threads: int,
    rounds: int,
    runs: int,
    warmup: int,
    heap: str = "system",
) -> dict[str, dict[str, float]]:
    import contextlib

    import torch

    import las2
    from las2.deploy.runtime import bound_heap_for_model, compact_heap

    torch.set_num_threads(threads)
    model = las2.create_model(name)
    if heap == "bounded" and not bound_heap_for_model(model):
        raise SystemExit("--heap bounded changed nothing (not glibc, or MALLOC_*/GLIBC_TUNABLES set)")
    with tempfile.TemporaryDirectory() as tmp:
        runners = {v: build_runner(v, model, height, width, threads, Path(tmp)) for v in variants}
        for runner in runners.values():
            for i in range(warmup):
                with compact_heap() if i == 0 else contextlib.nullcontext():  # a no-op unless bounded
                    runner()
        times: dict[str, list[float]] = {v: [] for v in variants}
        medians: dict[str, list[float]] = {v: [] for v in variants}
        for _ in range(rounds):
            for v, runner in runners.items():
                this_round = []
                for _ in range(runs):
                    start = time.perf_counter()
                    runner()
                    this_round.append((time.perf_counter() - start) * 1000.0)
                times[v].extend(this_round)
                medians[v].append(statistics.median(this_round))
    return {
        v: {"median_of_medians": statistics.median(medians[v]), "min": min(times[v]), "rounds": medians[v]}
        for v in variants
    }


MEMORY_CHILD = r"""
import json, sys
def rss():
    out = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key, value = line.split(":", 1)
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(value.split()[0]) / 1024.0
    return out
import las2
base = rss()["VmRSS"]
import torch
torch.set_num_threads(int(sys.argv[4]))
after_torch = rss()["VmRSS"]
name, variant, size = sys.argv[1], sys.argv[2], sys.argv[3]
h, w = (int(v) for v in size.split("x"))
model = las2.create_model(name, weights=sys.argv[5] or None)
if variant == "optimized":
    from las2.deploy.inference import optimize_for_inference
    model = optimize_for_inference(model, inplace=True)
left = torch.rand(1, 3, h, w) * 255
right = torch.rand(1, 3, h, w) * 255
with torch.inference_mode():
    for _ in range(2):
        model.infer(left, right)
peak = rss()["VmHWM"]
print(json.dumps({
    "baseline_import_las2_mb": base, "after_import_torch_mb": after_torch, "peak_mb": peak,
    "delta_over_import_las2_mb": peak - base, "delta_over_import_torch_mb": peak - after_torch,
}))
"""


def measure_memory(
    name: str, variant: str, height: int, width: int, threads: int, weights: str = ""
) -> dict[str, float]:
    """Peak RSS of inference in a fresh interpreter (see the module docstring); ``weights``: a file to load."""
    result = subprocess.run(
        [sys.executable, "-c", MEMORY_CHILD, name, variant, f"{height}x{width}", str(threads), weights],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="+", default=None, help="s m l h (default: all registered)")
    parser.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS, choices=sorted(VARIANTS))
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--memory", action="store_true", help="measure peak RSS instead of latency")
    parser.add_argument(
        "--onnx-exporter",
        default="auto",
        choices=("auto", "dynamo", "torchscript"),
        help="for the onnxruntime row",
    )
    parser.add_argument(
        "--uint8",
        action="store_true",
        help="uint8 input images, as StereoMatcher and las2 predict pass 8-bit images (ONNX: their float copies)",
    )
    parser.add_argument(
        "--heap",
        choices=("system", "bounded"),
        default="system",
        help="glibc's own allocator thresholds, or the heap StereoMatcher bounds on the CPU",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    parser.add_argument(
        "--weights", default="", help="--memory: load this checkpoint (give one model; default: random weights)"
    )
    args = parser.parse_args(argv)
    global ONNX_EXPORTER, UINT8_INPUTS
    ONNX_EXPORTER = args.onnx_exporter
    UINT8_INPUTS = args.uint8

    import las2

    names = [model_name(m) for m in args.models] if args.models else las2.list_models()
    from las2.deploy.precision import emulated_bf16_note

    if note := emulated_bf16_note("bf16" if any("bf16" in v for v in args.variants) else "fp32"):
        print(note)
    results: dict[str, Any] = {}
    if args.memory:
        print(f"peak RSS of two inferences at {args.height}x{args.width}, fresh process per row (MB)")
        print(
            "| model | variant | import las2 RSS | + import torch | peak | peak − import las2 | peak − import torch |"
        )
        print("|---|---|---:|---:|---:|---:|---:|")
        for name in names:
            for variant in ("original", "optimized"):
                r = measure_memory(name, variant, args.height, args.width, args.threads, args.weights)
                results[f"{name}/{variant}"] = r
                print(
                    f"| {name} | {variant} | {r['baseline_import_las2_mb']:.0f} "
                    f"| {r['after_import_torch_mb']:.0f} "
                    f"| {r['peak_mb']:.0f} | {r['delta_over_import_las2_mb']:.0f} "
                    f"| {r['delta_over_import_torch_mb']:.0f} |",
                    flush=True,
                )
    else:
        print(
            f"CPU latency, batch 1, fp32, {args.height}x{args.width}, {args.threads} threads, "
            f"{args.rounds} rounds x {args.runs} runs, heap {args.heap} (ms: median of round medians / min)"
        )
        print("| model | variant | what | median | min | vs eager |")
        print("|---|---|---|---:|---:|---:|")
        for name in names:
            r = time_variants(
                name,
                args.variants,
                args.height,
                args.width,
                args.threads,
                args.rounds,
                args.runs,
                args.warmup,
                args.heap,
            )
            results[name] = r
            ref = r.get("eager", {}).get("median_of_medians")
            for v, stats in r.items():
                speedup = f"{ref / stats['median_of_medians']:.2f}x" if ref else "–"
                print(
                    f"| {name} | {v} | {VARIANTS[v][0]} | {stats['median_of_medians']:.0f} "
                    f"| {stats['min']:.0f} | {speedup} |",
                    flush=True,
                )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
