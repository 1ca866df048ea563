"""Where the memory of one inference goes: peak RSS, heap, bytes in use, and the large allocations by operator.

Runs a model (optimized copy by default) at 384×1248 in this process and reports, above the process's state
after ``import torch``:

- ``peak_rss_mb``: the kernel's high-water mark (VmHWM; Linux);
- ``peak_heap_mb`` / ``peak_in_use_mb``: glibc's heap size (arena + mmapped blocks) and the bytes malloc'd and
  not yet freed, sampled every 0.5 ms from a second thread (``mallinfo2``; glibc ≥ 2.33);
- ``in_use_after_mb``: bytes still in use after the forwards (weights, reused workspaces, library caches);
- ``large_allocations``: with ``--by-op``, one profiled forward's allocations of at least 1 MB, grouped by the
  innermost operator that made them (``torch.profiler`` memory events).

``--predict`` runs ``StereoMatcher.predict`` on uint8 arrays (disparity and confidence) instead of the bare
model, with the matcher's own heap policy (``--heap bounded``, its default: glibc's heap bounded and the first
call compacted; ``--heap system``: glibc's own thresholds); ``--bound-heap`` bounds the bare model's process
the same way (:func:`las2.deploy.runtime.bound_heap`, with :func:`~las2.deploy.runtime.compact_heap` around the
first run); ``--thresholds MMAP_MB TRIM_MB`` bounds it at other thresholds instead (then compacting the first
run itself). Also reported: minor page faults and system time per run after the first, what a low mmap threshold
costs on every call.

The difference between the heap and the bytes in use is fragmentation. Allocator settings such as
``GLIBC_TUNABLES=glibc.malloc.mmap_threshold=1048576`` or ``MKL_DISABLE_FAST_MM=1`` can be tried from the
environment::

    python benchmarks/memory_trace.py --model las2-s --precision bf16 --by-op
    python benchmarks/memory_trace.py --precision bf16 --predict --runs 4
    python benchmarks/memory_trace.py --predict --runs 4 --heap system
    python benchmarks/memory_trace.py --predict --runs 4 --thresholds 4 64      # a lower bound: more page faults
    GLIBC_TUNABLES=glibc.malloc.mmap_threshold=1048576 python benchmarks/memory_trace.py --precision bf16

Prints one JSON object. Linux with glibc only.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import contextlib
import ctypes
import json
import sys
import threading
import time

_FIELDS = ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in _FIELDS]


def _libc():
    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = _MallInfo2
    return libc


def _status_mb(key: str) -> float:
    from las2.eval.latency import _rss_mb  # VmRSS / VmHWM of this process, MB

    value = _rss_mb(key)
    if value is None:
        raise SystemExit(f"{key} is not in /proc/self/status (this benchmark needs Linux)")
    return value


def _large_allocations(run, min_bytes: int = 1 << 20) -> dict[str, object]:
    """Allocations of at least ``min_bytes`` in one call of ``run``, by the innermost operator making them."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        run()
    events = list(prof.profiler.kineto_results.events())
    ops = sorted((e for e in events if e.name() != "[memory]"), key=lambda e: e.start_ns())
    starts = [e.start_ns() for e in ops]
    by_op: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    total = count = 0
    for event in events:
        if event.name() != "[memory]" or event.nbytes() < min_bytes:
            continue
        t = event.start_ns()
        j = bisect.bisect_right(starts, t) - 1
        while j >= 0 and not ops[j].start_ns() <= t <= ops[j].start_ns() + ops[j].duration_ns():
            j -= 1
        name = ops[j].name() if j >= 0 else "?"
        by_op[name][0] += event.nbytes() / 2**20
        by_op[name][1] += 1
        total += event.nbytes()
        count += 1
    top = sorted(by_op.items(), key=lambda kv: -kv[1][0])[:15]
    return {
        "count": count,
        "total_mb": round(total / 2**20, 1),
        "by_op": {name: {"mb": round(mb, 1), "count": n} for name, (mb, n) in top},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="las2-s")
    parser.add_argument("--weights", default=None)
    parser.add_argument("--precision", default="fp32", choices=("fp32", "bf16"))
    parser.add_argument("--no-optimize", action="store_true", help="the model as built, not the optimized copy")
    parser.add_argument(
        "--no-onednn-fusion",
        action="store_true",
        help="bf16: the GEMM blocks and separate activations instead of oneDNN fused epilogues",
    )
    parser.add_argument("--size", type=int, nargs=2, default=(384, 1248), metavar=("H", "W"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=2, help="forwards (the first one included)")
    parser.add_argument("--by-op", action="store_true", help="also list one forward's allocations ≥ 1 MB by operator")
    parser.add_argument(
        "--predict",
        action="store_true",
        help="run StereoMatcher.predict on uint8 H×W×3 arrays (disparity and confidence) instead of the bare model",
    )
    parser.add_argument(
        "--bound-heap",
        action="store_true",
        help="the bare model: bound_heap() after building, compact_heap() around the first run (as StereoMatcher)",
    )
    parser.add_argument(
        "--heap",
        choices=("bounded", "system"),
        default="bounded",
        help="--predict: StereoMatcher(heap=...), bounded (its default) or glibc's own thresholds",
    )
    parser.add_argument(
        "--thresholds",
        type=int,
        nargs=2,
        metavar=("MMAP_MB", "TRIM_MB"),
        default=None,
        help="bound_heap(MMAP_MB, TRIM_MB) instead of the model's own thresholds, first run compacted",
    )
    args = parser.parse_args(argv)

    import resource

    libc = _libc()
    import torch

    rss_base = _status_mb("VmRSS")
    info = libc.mallinfo2()
    in_use_base = (info.uordblks + info.hblkhd) / 2**20

    import las2
    from las2.deploy.inference import optimize_for_inference
    from las2.deploy.precision import emulated_bf16_note
    from las2.deploy.runtime import bound_heap, bound_heap_for_model, compact_heap, heap_bound

    if note := emulated_bf16_note(args.precision):
        print(note, file=sys.stderr)

    torch.set_num_threads(args.threads)
    h, w = args.size
    if args.predict:
        import numpy as np

        if args.no_onednn_fusion:
            raise SystemExit("--no-onednn-fusion applies to the bare model, not to --predict")
        if args.bound_heap:  # the matcher's own bounded heap (--heap bounded)
            args.heap = "bounded"
        if args.thresholds:  # bounded below, at the given thresholds
            args.heap = "system"
        matcher = las2.StereoMatcher(
            args.model, weights=args.weights, optimize=not args.no_optimize, precision=args.precision, heap=args.heap
        )
        if args.heap == "bounded" and not matcher.heap_bounded:
            raise SystemExit("--heap bounded changed nothing (not glibc, or MALLOC_*/GLIBC_TUNABLES set)")
        rng = np.random.default_rng(0)
        left_rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        right_rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    else:
        model = las2.create_model(args.model, weights=args.weights).eval()
        if not args.no_optimize:
            model = optimize_for_inference(
                model, inplace=True, precision=args.precision, onednn_fusion=not args.no_onednn_fusion
            )
        left = torch.rand(1, 3, h, w) * 255
        right = torch.rand(1, 3, h, w) * 255
    if args.thresholds:
        mmap_mb, trim_mb = args.thresholds
        if not bound_heap(mmap_threshold=mmap_mb << 20, trim_threshold=trim_mb << 20):
            raise SystemExit("--thresholds: bound_heap() changed nothing (not glibc, or MALLOC_*/GLIBC_TUNABLES set)")
    elif args.bound_heap and not args.predict:
        if not bound_heap_for_model(model):  # what StereoMatcher sets
            raise SystemExit("--bound-heap: bound_heap() changed nothing (not glibc, or MALLOC_*/GLIBC_TUNABLES set)")
    peak = {"in_use": 0.0, "heap": 0.0}
    done = threading.Event()

    def poll() -> None:
        while not done.is_set():
            m = libc.mallinfo2()
            peak["in_use"] = max(peak["in_use"], (m.uordblks + m.hblkhd) / 2**20)
            peak["heap"] = max(peak["heap"], (m.arena + m.hblkhd) / 2**20)
            time.sleep(0.0005)

    def run() -> None:
        if args.predict:
            matcher.predict(left_rgb, right_rgb)  # compacts its own first call when the heap is bound
            return
        with torch.inference_mode():
            if args.no_optimize:
                model(left, right, test_mode=True)
            else:
                model(left, right)

    sampler = threading.Thread(target=poll, daemon=True)
    sampler.start()
    compact_here = not args.predict or args.thresholds  # else the matcher compacts its own first call
    for i in range(args.runs):
        if i == 1:
            usage = resource.getrusage(resource.RUSAGE_SELF)
        with compact_heap() if i == 0 and compact_here else contextlib.nullcontext():
            run()
    later = resource.getrusage(resource.RUSAGE_SELF) if args.runs > 1 else None
    done.set()
    sampler.join()
    info = libc.mallinfo2()
    report = {
        "model": args.model,
        "precision": args.precision,
        "optimized": not args.no_optimize,
        "predict": args.predict,
        "heap_thresholds_mb": None if heap_bound() is None else [t >> 20 for t in heap_bound()],
        "onednn_fusion": not args.no_onednn_fusion,
        "size": [h, w],
        "threads": args.threads,
        "peak_rss_mb": round(_status_mb("VmHWM") - rss_base, 1),
        "peak_heap_mb": round(peak["heap"] - in_use_base, 1),
        "peak_in_use_mb": round(peak["in_use"] - in_use_base, 1),
        "in_use_after_mb": round((info.uordblks + info.hblkhd) / 2**20 - in_use_base, 1),
    }
    if later is not None:
        report["page_faults_per_later_run"] = round((later.ru_minflt - usage.ru_minflt) / (args.runs - 1))
        report["system_ms_per_later_run"] = round(1000 * (later.ru_stime - usage.ru_stime) / (args.runs - 1), 1)
    if args.by_op:
        report["large_allocations"] = _large_allocations(run)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
