"""Many pairs: ``las2 predict`` over a folder (decoding and writing overlapped with inference) against the same
work one pair at a time, and resident memory over a long run of predictions.

Throughput (``throughput``): ``--pairs`` copies of one pair (default KITTI 2015 000046_10, 375×1242) are written
into two temporary folders. Then, alternating in each repetition on the same warm matcher:

- one at a time: decode → predict → write (PFM + colour PNG), one pair after another in one thread;
- pipelined: what ``las2 predict LEFT_DIR RIGHT_DIR`` runs (:func:`las2.inference.pipeline.run_pipeline`: a reader
  thread decodes pair k + 1 and a writer thread writes pair k − 1 while pair k is predicted).

Memory (``memory``): ``--predictions`` calls of ``StereoMatcher.predict`` on one decoded pair; the process's
resident set (VmRSS) is read after every call. Reported: RSS after the warm-up calls, at the end, the largest
value, the least-squares slope over the calls after warm-up (MB per 1,000 predictions), and the RSS right after
``import torch`` and after building the matcher, to read the others against.

Usage::

    python benchmarks/many_pairs.py throughput --root ../shared/data --pairs 100 --optimize --precision bf16
    python benchmarks/many_pairs.py throughput --root ../shared/data --pairs 100 --optimize --precision bf16 --compile
    python benchmarks/many_pairs.py memory --root ../shared/data --predictions 1000 --optimize
    python benchmarks/many_pairs.py memory --root ../shared/data --predictions 1000 --optimize \
        --heap system                                     # glibc's own thresholds instead of StereoMatcher's bound
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

KITTI_PAIR = ("KITTI2015/training/image_2/000046_10.png", "KITTI2015/training/image_3/000046_10.png")


def rss_mb() -> float:
    """The process's current resident set size (MB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS not found (Linux only)")


def make_folders(left: Path, right: Path, folder: Path, pairs: int) -> tuple[Path, Path]:
    """``pairs`` copies of one pair as LEFT/0000.png…, RIGHT/0000.png… (same file name on both sides)."""
    dirs = (folder / "left", folder / "right")
    for source, target in zip((left, right), dirs, strict=True):
        target.mkdir(parents=True)
        for i in range(pairs):
            shutil.copyfile(source, target / f"{i:04d}{source.suffix}")
    return dirs


def _steps(matcher, right_dir: Path, out: Path):
    """The read / infer / write steps of one pair, shared by both ways of running them."""
    from las2.inference.image_input import check_pair, to_rgb
    from las2.outputs import write_outputs

    def read(left_path: Path):
        left_rgb, right_rgb = to_rgb(left_path, keep_uint8=True), to_rgb(right_dir / left_path.name, keep_uint8=True)
        check_pair(left_rgb, right_rgb)
        return left_rgb, right_rgb

    def infer(pair):
        return matcher.predict(pair[0], pair[1])

    def write(left_path, pair, result):
        write_outputs(out, left_path.stem, ["pfm", "color"], result.disparity, result.confidence, pair[0])

    return read, infer, write


def run_serial(matcher, left_dir: Path, right_dir: Path, out: Path) -> None:
    read, infer, write = _steps(matcher, right_dir, out)
    for left_path in sorted(left_dir.iterdir()):
        pair = read(left_path)
        write(left_path, pair, infer(pair))


def run_pipelined(matcher, left_dir: Path, right_dir: Path, out: Path) -> None:
    from las2.inference.pipeline import run_pipeline

    run_pipeline(sorted(left_dir.iterdir()), *_steps(matcher, right_dir, out))


def throughput(args: argparse.Namespace, matcher, left: Path, right: Path, pair) -> dict:
    rows: dict[str, list[float]] = {"one at a time": [], "pipelined": []}
    with tempfile.TemporaryDirectory() as tmp:
        left_dir, right_dir = make_folders(left, right, Path(tmp) / "in", args.pairs)
        matcher.predict(*pair)  # warm-up
        for rep in range(args.reps):
            for name, run in (("one at a time", run_serial), ("pipelined", run_pipelined)):
                out = Path(tmp) / f"out-{rep}-{name[:3]}"
                out.mkdir()
                start = time.perf_counter()
                run(matcher, left_dir, right_dir, out)
                seconds = time.perf_counter() - start
                assert len(list(out.glob("*_disp.pfm"))) == args.pairs
                rows[name].append(args.pairs / seconds)
                print(f"rep {rep} {name}: {args.pairs / seconds:.2f} pairs/s", file=sys.stderr)
                shutil.rmtree(out)
    return {name: {"pairs_per_s_best": max(v), "pairs_per_s_each": v} for name, v in rows.items()}


def memory(args: argparse.Namespace, matcher, left: Path, right: Path, pair) -> dict:
    left_rgb, right_rgb = pair
    trace = []
    for i in range(args.predictions):
        matcher.predict(left_rgb, right_rgb)
        trace.append(rss_mb())
        if (i + 1) % 100 == 0:
            print(f"{i + 1} predictions: RSS {trace[-1]:.1f} MB", file=sys.stderr)
    after = np.asarray(trace[args.warmup :])
    slope = float(np.polyfit(np.arange(after.size), after, 1)[0]) * 1000.0 if after.size > 1 else 0.0
    return {
        "predictions": args.predictions,
        "rss_after_warmup_mb": trace[args.warmup - 1],
        "rss_end_mb": trace[-1],
        "rss_max_mb": max(trace),
        "growth_after_warmup_mb": max(after) - trace[args.warmup - 1],
        "slope_mb_per_1000": slope,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=["throughput", "memory"])
    parser.add_argument("--root", default="../shared/data", help="folder holding KITTI2015/ (for the default pair)")
    parser.add_argument("--left", default="", help="left image (default: KITTI 2015 000046_10 under --root)")
    parser.add_argument("--right", default="")
    parser.add_argument("--model", default="las2-s")
    parser.add_argument("--optimize", action="store_true")
    parser.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    parser.add_argument("--compile", action="store_true", help="StereoMatcher(compile=True); compiled at warm-up")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("--predictions", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument(
        "--heap",
        choices=["bounded", "system"],
        default="bounded",
        help="StereoMatcher(heap=...): bounded (the default, as las2 predict on a folder) or glibc's own",
    )
    parser.add_argument("--json", default="", help="also write the result as JSON here")
    args = parser.parse_args(argv)
    left = Path(args.left or Path(args.root) / KITTI_PAIR[0])
    right = Path(args.right or Path(args.root) / KITTI_PAIR[1])

    import torch  # noqa: F401  (the baseline the figures above it are read against)

    rss_torch = rss_mb()
    from las2.inference.api import StereoMatcher
    from las2.inference.image_input import to_rgb

    matcher = StereoMatcher(
        args.model,
        device="cpu",
        threads=args.threads,
        optimize=args.optimize,
        precision=args.precision,
        compile=args.compile,
        heap=args.heap,
    )
    if args.heap == "bounded" and not matcher.heap_bounded:
        raise SystemExit("--heap bounded changed nothing (not glibc, or MALLOC_*/GLIBC_TUNABLES set)")
    pair = (to_rgb(left, keep_uint8=True), to_rgb(right, keep_uint8=True))
    started = rss_mb()
    result = (throughput if args.mode == "throughput" else memory)(args, matcher, left, right, pair)
    result.update(
        mode=args.mode,
        model=args.model,
        optimize=args.optimize,
        precision=args.precision,
        compile=args.compile,
        heap=args.heap,
        threads=args.threads,
        size=list(pair[0].shape[:2]),
        rss_after_import_torch_mb=rss_torch,
        rss_after_model_mb=started,
    )
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
