"""Where the time of ``las2 predict LEFT RIGHT -o OUT`` goes, from process start to exit, phase by phase.

Each repetition is a fresh Python process that runs the steps of ``las2 predict`` on one pair in the command's
order (the same functions: the CLI parser, ``choose_model`` / ``create_model``, ``optimize_for_inference``,
``StereoMatcher.predict``, ``write_outputs``) with a clock between them, then a second forward to separate the
first call's setup from the forward itself, and a forward with confidence. The parent measures the time from
spawning the process to its exit, so interpreter start and exit are phases too. Then ``las2 predict`` itself is
timed end to end in fresh processes.

``--compare`` adds a column with the steps as ``las2 predict`` ran them before its start-up work (every command
module and tqdm imported for the parser, the heap bounded and the first call compacted for a single pair, the
interpreter's last garbage collection at exit), the processes of both columns interleaved so that both see the
same machine. Prints a markdown table.

    python benchmarks/predict_phases.py LEFT RIGHT --runs 5 --threads 2 --compare
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

PHASES = (
    ("start", "Python start"),
    ("cli", "CLI imports and argument parsing"),
    ("torch", "import torch"),
    ("las2_model_code", "import las2's model code"),
    ("weights", "build the model, load the shipped weights"),
    ("optimize", "inference copy (optimize_for_inference)"),
    ("read", "read the pair (2 PNGs; `las2 predict` now reads it while the model loads)"),
    ("setup", "first-call setup (first call − second call)"),
    ("forward", "forward (second call)"),
    ("write", "write pfm, png16, color"),
    ("exit", "interpreter exit"),
)
EXTRA = (("confidence", "confidence (only with --save conf; not in the sum)"),)


def child(args: argparse.Namespace) -> None:
    """One process: the steps of ``las2 predict`` with a clock between them; prints the phases (s) as JSON."""
    t0 = time.perf_counter()
    marks: dict[str, float] = {}

    def mark(name: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        marks[name] = now - t0
        t0 = now

    import las2.cli

    commands = None if args.before else ["predict"]
    parser = las2.cli.build_parser(commands)
    out_dir = tempfile.mkdtemp(prefix="las2_phases_")
    cli_args = parser.parse_args(["predict", args.left, args.right, "-o", out_dir, "--threads", str(args.threads)])
    if args.before:
        import tqdm  # noqa: F401  (imported by the command before its pair count was known)
    mark("cli")
    import torch  # noqa: F401

    from las2.deploy.runtime import set_threads

    set_threads(cli_args.threads)
    mark("torch")
    import las2.deploy.inference
    import las2.inference.api
    import las2.models  # noqa: F401

    mark("las2_model_code")
    from las2.models.registry import create_model
    from las2.models.select import choose_model

    choice = choose_model(None, "default")
    model = create_model(choice.name, weights=choice.weights)
    mark("weights")
    fast = las2.deploy.inference.optimize_for_inference(model, inplace=True)
    heap = "bounded" if args.before else "system"
    matcher = las2.inference.api.StereoMatcher(fast, device="cpu", threads=cli_args.threads, heap=heap)
    mark("optimize")
    from las2.inference.image_input import check_pair, to_rgb

    left, right = to_rgb(cli_args.left, keep_uint8=True), to_rgb(cli_args.right, keep_uint8=True)
    check_pair(left, right)
    mark("read")
    result = matcher.predict(left, right, confidence=False)
    mark("first_call")
    result = matcher.predict(left, right, confidence=False)
    mark("forward")
    matcher.predict(left, right, confidence=True)
    mark("with_confidence")
    from pathlib import Path

    from las2.outputs import write_outputs

    kinds = ["pfm", "png16", "color"]

    def write(some: list[str]) -> list[Path]:
        return write_outputs(Path(out_dir), "pair", some, result.disparity, None, left, None)

    if args.before:
        write(kinds)
    else:  # as las2 predict writes one pair's files: a thread each
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(len(kinds)) as pool:
            list(pool.map(write, ([k] for k in kinds)))
    mark("write")
    print(json.dumps({"marks": marks, "end": time.time(), "out": out_dir}), flush=True)
    if not args.before:
        import gc

        gc.freeze()  # as las2.cli.main does when it runs as the process


def run_child(argv: list[str], env: dict[str, str]) -> dict[str, float]:
    """One child process; its phases in seconds (keys of PHASES and EXTRA)."""
    spawned = time.time()
    proc = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, check=True)
    exited = time.time()
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    shutil.rmtree(line["out"], ignore_errors=True)
    raw = line["marks"]
    phases = {k: raw[k] for k in ("cli", "torch", "las2_model_code", "weights", "optimize", "read", "write")}
    phases["forward"] = raw["forward"]
    phases["setup"] = raw["first_call"] - raw["forward"]
    phases["confidence"] = raw["with_confidence"] - raw["forward"]
    phases["start"] = (line["end"] - spawned) - sum(raw.values())
    phases["exit"] = exited - line["end"]
    return phases


def end_to_end(args: argparse.Namespace, env: dict[str, str]) -> float:
    """Wall time (s) of one ``las2 predict LEFT RIGHT -o OUT --threads N`` process."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "las2.cli", "predict", args.left, args.right, "-o", out]
        cmd += ["--threads", str(args.threads)]
        start = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env, check=True)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("left")
    parser.add_argument("right")
    parser.add_argument("--runs", type=int, default=5, help="fresh processes per column (default 5)")
    parser.add_argument("--threads", type=int, default=2, help="--threads of the runs (default 2)")
    parser.add_argument(
        "--compare", action="store_true", help="also run the steps as before the start-up work, interleaved"
    )
    parser.add_argument("--no-end-to-end", action="store_true", help="skip timing `las2 predict` itself")
    parser.add_argument("--before", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    env = {**os.environ}
    argv = [__file__, args.left, args.right, "--threads", str(args.threads), "--child"]
    columns = {"now": argv, **({"before": [*argv, "--before"]} if args.compare else {})}
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in columns}
    walls: list[float] = []
    for _ in range(args.runs):  # interleaved, so that a change in the machine's load hits every column alike
        for name, child_argv in columns.items():
            runs[name].append(run_child(child_argv, env))
        if not args.no_end_to_end:
            walls.append(end_to_end(args, env) * 1000)
    names = list(columns)
    print(f"| phase | {' | '.join(f'{n}: median ms (min)' for n in names)} |")
    print(f"|---|{'---:|' * len(names)}")

    def row(label: str, per_column: dict[str, list[float]]) -> None:
        cells = [f"{statistics.median(per_column[n]):.0f} ({min(per_column[n]):.0f})" for n in names]
        print(f"| {label} | {' | '.join(cells)} |")

    for key, label in PHASES + EXTRA:
        row(label, {n: [r[key] * 1000 for r in runs[n]] for n in names})
    row("**sum: one `las2 predict`**", {n: [sum(r[k] for k, _ in PHASES) * 1000 for r in runs[n]] for n in names})
    if walls:
        print(f"\n`las2 predict` end to end (now): median {statistics.median(walls):.0f} ms, min {min(walls):.0f} ms")


if __name__ == "__main__":
    main()
