"""``las2 bench``: inference latency and peak memory under one protocol."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from las2.commands.common import MATCHERS

NAME = "bench"
HELP = "measure inference latency and peak memory of one or more models"
DESCRIPTION = """\
Latency protocol: batch 1 at 384x1248 (default; --size 480x640 for the other setting) on random inputs,
inference mode, warm-up runs then timed runs (default 50/100 on CUDA, 3/10 on the CPU). CUDA runs are
synchronised and timed with CUDA events; CPU runs with a wall clock. fp32 eager by default; --precision fp16
(or --fp16) autocasts, --compile uses torch.compile (with --optimize: the fast path without its GEMM
blocks, which the compiler fuses better; the fastest CPU path with --precision bf16). Reports median / mean /
p90 / min latency, fps and peak memory (CUDA: max allocated; CPU: peak resident set size during the runs),
with the device name and thread count. --model sgbm times the OpenCV baseline (with its left-right check) on the CPU.
Each model runs in a fresh Python process (--no-isolate: all in this one), so that memory, allocator
and thread-pool state of one model do not leak into the next one's numbers.
"""


MAX_BENCH_SIDE = 8192  # px per side
MAX_RUNS = 10000
MAX_BATCH = 64


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", nargs="+", default=["las2-m"], help=f"one or more of {MATCHERS}")
    parser.add_argument("--size", default="384x1248", help="HEIGHTxWIDTH, multiples of 32 (e.g. 480x640)")
    parser.add_argument("--device", default="auto", help="cpu, cuda, cuda:N or auto (cuda when available)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch / OpenCV")
    parser.add_argument("--warmup", type=int, default=None, help="warm-up runs (default 50 CUDA / 3 CPU)")
    parser.add_argument("--runs", type=int, default=None, help="timed runs (default 100 CUDA / 10 CPU)")
    parser.add_argument(
        "--amp", choices=("none", "fp16", "bf16"), default=None, help="deprecated: use --precision (same values)"
    )
    parser.add_argument("--fp16", action="store_true", help="deprecated: use --precision fp16")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the model first (the first run at a size compiles, which takes minutes on a small CPU)",
    )
    parser.add_argument(
        "--optimize", action="store_true", help="time the inference-only fast path (las2.deploy; same outputs)"
    )
    parser.add_argument(
        "--precision",
        choices=("fp32", "bf16", "fp16"),
        default="fp32",
        help="bf16: with --optimize bfloat16 weights (oneDNN/AMX), else bf16 autocast; fp32 with a warning where "
        "the CPU has no native bf16. fp16: float16 autocast (CUDA)",
    )
    parser.add_argument("--batch-size", type=int, default=1, help="batch size (default 1)")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the results as JSON")
    parser.add_argument(
        "--no-isolate",
        action="store_true",
        help="time all models in this process (default: a fresh process per model, for clean memory numbers)",
    )


def format_table(results: list[dict]) -> str:
    """Markdown table of bench results."""
    header = [
        "Model",
        "Size",
        "Device",
        "Threads",
        "AMP",
        "Precision",
        "Median (ms)",
        "Mean (ms)",
        "P90 (ms)",
        "Min (ms)",
    ]
    header += ["FPS", "Peak mem (MB)"]
    lines = ["| " + " | ".join(header) + " |", "|---|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        lat = r["latency_ms"]
        mem = r.get("peak_memory_mb", r.get("peak_rss_mb"))
        mem_txt = "–" if mem is None else f"{mem:.0f}"
        if "peak_rss_delta_mb" in r:
            mem_txt += f" (+{r['peak_rss_delta_mb']:.0f})"
        lines.append(
            f"| {r['model']} | {r['height']}x{r['width']} | {r['device']} | {r['threads']} | {r['amp']} "
            f"| {r.get('precision', 'fp32')}{' opt' if r.get('optimize') else ''} "
            f"| {lat['median']:.1f} | {lat['mean']:.1f} | {lat['p90']:.1f} | {lat['min']:.1f} "
            f"| {r['fps']:.2f} | {mem_txt} |"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from las2.commands.common import MAX_THREADS, check_number, prepare_output_file, warn_threads_above_cores
    from las2.devices import resolve_device
    from las2.errors import InputError
    from las2.eval.latency import SIZE_PRESETS, measure_latency, measure_latency_subprocess, parse_size

    height, width = SIZE_PRESETS.get(args.size) or parse_size(args.size)
    check_number(height, "--size height", le=MAX_BENCH_SIDE, unit="px")
    check_number(width, "--size width", le=MAX_BENCH_SIDE, unit="px")
    check_number(args.threads, "--threads", ge=1, le=MAX_THREADS)
    warn_threads_above_cores(args.threads)
    check_number(args.warmup, "--warmup", ge=0, le=MAX_RUNS)
    check_number(args.runs, "--runs", ge=1, le=MAX_RUNS)
    check_number(args.batch_size, "--batch-size", ge=1, le=MAX_BATCH)
    if args.json is not None:
        prepare_output_file(args.json, flag="--json")
    import torch

    device = resolve_device(args.device)
    from las2.inference.classical import size_multiple

    if any(height % size_multiple(m) or width % size_multiple(m) for m in args.model):
        raise InputError(f"LAS2 models need a size that is a multiple of 32, got {height}x{width}")
    import warnings

    from las2.deploy.precision import emulated_bf16_note, resolve_precision

    if args.fp16 or args.amp is not None:  # the deprecated spellings keep their meaning: autocast around the model
        flag = "--fp16" if args.fp16 else f"--amp {args.amp}"
        warnings.warn(f"{flag} is deprecated (next release drops it); use --precision", FutureWarning, stacklevel=1)
        amp = "fp16" if args.fp16 else args.amp
        asked = args.precision
    else:
        amp = "fp16" if args.precision == "fp16" else "none"
        asked = "fp32" if args.precision == "fp16" else args.precision
    precision = resolve_precision(asked, device)  # a fallback prints one las2: warning: line (las2.cli)
    if device == "cpu" and (note := emulated_bf16_note(amp, "--amp bf16 runs without native instructions here")):
        print(f"las2 bench: {note}", file=sys.stderr)  # timed as asked (a benchmark), but say why it is slow
    options = {
        "height": height,
        "width": width,
        "device": device,
        "warmup": args.warmup,
        "runs": args.runs,
        "threads": args.threads,
        "amp_dtype": amp,
        "compile": args.compile,
        "optimize": args.optimize,
        "precision": precision,
        "batch_size": args.batch_size,
    }
    results = []
    for model in args.model:
        if args.no_isolate:
            results.append({**measure_latency(model, **options), "isolated": False})
            if device.startswith("cuda"):
                torch.cuda.empty_cache()
        else:
            results.append(measure_latency_subprocess(model, **options))
    print(format_table(results))
    r0 = results[0]
    print(f"device: {r0['device_name']}; timing: {r0['timing']}; warm-up {r0['warmup']}, runs {r0['runs']}")
    if any("peak_rss_mb" in r for r in results):
        print("CPU memory: peak RSS during the runs (+ increase over the RSS after loading the model)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"kind": "bench", "results": results}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
