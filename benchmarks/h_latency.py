"""LAS2-H CPU latency per iteration count, and peak resident memory of one inference.

Usage::

    python benchmarks/h_latency.py                    # 384×1248, 2 threads, iters 1 4 8, 1 warm-up + 5 runs each
    python benchmarks/h_latency.py --repeat 2         # the whole sweep twice; reports the min of the medians too
    python benchmarks/h_latency.py --rss-only         # only the peak-RSS measurement (fresh process, iters 4)

Latency (wall clock; the process's CPU seconds are reported beside it, since on shared cores the wall time
mostly measures the other tenants): ``torch.inference_mode``, batch 1, random weights (numerically irrelevant for
speed), random images in 0..255, inference mode (``test_mode=True``: only the last iteration is upsampled).

Peak RSS: a fresh child process reads its peak RSS (VmHWM) after ``import las2`` (the baseline), after building
the model, and after one forward pass; it runs before the latency sweep.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time


def _peak_rss_mib() -> float:
    """Peak resident set size of this process so far, MiB.

    Reads ``VmHWM`` from ``/proc/self/status`` (per address space, reset by exec). ``ru_maxrss`` is only a
    fallback: Linux carries it across fork + exec, so a child started by a large parent would report the parent's.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def _build(threads: int):
    import torch

    import las2

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    return torch, las2.create_model("las2-h").eval()


def measure_latency(height: int, width: int, iters: list[int], runs: int, warmup: int, threads: int) -> dict:
    """Median / min seconds per forward pass for each iteration count."""
    torch, model = _build(threads)
    g = torch.Generator().manual_seed(0)
    left = torch.rand(1, 3, height, width, generator=g) * 255
    right = torch.rand(1, 3, height, width, generator=g) * 255
    results = {}
    with torch.inference_mode():
        for n in iters:
            for _ in range(warmup):
                model(left, right, iters=n, test_mode=True)
            times, cpu = [], []
            for _ in range(runs):
                start, start_cpu = time.perf_counter(), time.process_time()
                model(left, right, iters=n, test_mode=True)
                times.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
            results[n] = {
                "median_s": statistics.median(times),
                "min_s": min(times),
                "runs_s": times,
                "median_cpu_s": statistics.median(cpu),
            }
            print(
                f"iters={n}: median {results[n]['median_s']:.3f} s, min {results[n]['min_s']:.3f} s, "
                f"median CPU time {results[n]['median_cpu_s']:.3f} s",
                flush=True,
            )
    return results


def _rss_child(height: int, width: int, iters: int, threads: int) -> None:
    import las2  # noqa: F401  (the baseline: the package itself is light)

    baseline = _peak_rss_mib()
    torch, model = _build(threads)
    built = _peak_rss_mib()
    left = torch.rand(1, 3, height, width) * 255
    with torch.inference_mode():
        model(left, left.roll(-8, dims=-1), iters=iters, test_mode=True)
    peak = _peak_rss_mib()
    print(json.dumps({"after_import_las2_mib": baseline, "after_model_mib": built, "peak_mib": peak}))


def measure_rss(height: int, width: int, iters: int, threads: int) -> dict:
    """Peak RSS (MiB) of a fresh process that runs one inference."""
    command = [sys.executable, __file__, "--rss-child", f"--height={height}", f"--width={width}"]
    command += [f"--iters={iters}", f"--threads={threads}"]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result["delta_over_import_mib"] = result["peak_mib"] - result["after_import_las2_mib"]
    result["delta_over_model_mib"] = result["peak_mib"] - result["after_model_mib"]
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--iters", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=1, help="repeat the latency sweep (noisy shared CPUs)")
    parser.add_argument("--rss-iters", type=int, default=4)
    parser.add_argument("--rss-only", action="store_true")
    parser.add_argument("--rss-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.rss_child:
        _rss_child(args.height, args.width, args.iters[0], args.threads)
        return 0
    report: dict = {"size": [args.height, args.width], "threads": args.threads}
    report["rss"] = measure_rss(args.height, args.width, args.rss_iters, args.threads)
    print(f"peak RSS at iters={args.rss_iters}: {report['rss']}", flush=True)
    if not args.rss_only:
        sweeps = [
            measure_latency(args.height, args.width, args.iters, args.runs, args.warmup, args.threads)
            for _ in range(args.repeat)
        ]
        report["latency"] = sweeps
        report["min_of_medians_s"] = {n: min(s[n]["median_s"] for s in sweeps) for n in args.iters}
        report["min_s"] = {n: min(s[n]["min_s"] for s in sweeps) for n in args.iters}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
