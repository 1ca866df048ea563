"""Where onnxruntime spends its time on an exported LAS2 graph: node time grouped by op type and module scope.

Exports the model with the TorchScript exporter (its node names carry the module path, e.g.
``/update_block/gru04/conv1/Conv``), runs ``--runs`` profiled inferences on random 0–255 inputs with
onnxruntime's built-in profiler, and prints the mean per-call time by ONNX op type and by the first
``--depth`` levels of the module path. Random weights: the cost does not depend on their values.

Usage::

    python benchmarks/ort_profile.py --model h                     # 384x1248, 2 threads, opset 17
    python benchmarks/ort_profile.py --model s --depth 2 --rows 25
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import defaultdict
from pathlib import Path


def _scope(node_name: str, depth: int) -> str:
    parts = [p for p in node_name.split("/") if p]
    return "/".join(parts[:-1][:depth]) or "(top)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="h", help="s, m, l or h (or a registered name)")
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--depth", type=int, default=2, help="module-path levels to group by")
    parser.add_argument("--rows", type=int, default=20)
    parser.add_argument("--opset", type=int, default=17)
    parser.add_argument("--nodes", action="store_true", help="also list the slowest single nodes")
    args = parser.parse_args()

    import numpy as np
    import onnxruntime as ort
    import torch

    import las2
    from las2.deploy.onnx import export_onnx

    name = args.model if args.model.startswith("las2") else f"las2-{args.model}"
    torch.manual_seed(0)
    model = las2.create_model(name).eval()
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(model, Path(tmp) / "model.onnx", args.height, args.width, opset=args.opset)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.intra_op_num_threads = args.threads
        options.inter_op_num_threads = 1
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(tmp) / "ort")
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(0)
        feed = {n: rng.uniform(0, 255, (1, 3, args.height, args.width)).astype(np.float32) for n in ("left", "right")}
        session.run(None, feed)  # warm-up (also profiled; excluded below by run index)
        for _ in range(args.runs):
            session.run(None, feed)
        events = json.loads(Path(session.end_profiling()).read_text())

    by_op: dict[str, float] = defaultdict(float)
    by_scope: dict[str, float] = defaultdict(float)
    by_node: dict[str, float] = defaultdict(float)
    runs = [e for e in events if e.get("cat") == "Session" and e.get("name") == "model_run"]
    start_timed = runs[1]["ts"] if len(runs) > 1 else 0
    for event in events:
        if event.get("cat") != "Node" or not event.get("name", "").endswith("_kernel_time"):
            continue
        if event["ts"] < start_timed:
            continue
        node = event["name"][: -len("_kernel_time")]
        micros = float(event["dur"])
        by_op[event.get("args", {}).get("op_name", "?")] += micros
        by_scope[_scope(node, args.depth)] += micros
        by_node[f"{node} ({event.get('args', {}).get('op_name', '?')})"] += micros
    total = sum(by_op.values())
    timed_runs = max(1, len(runs) - 1)
    mean_run_ms = sum(r["dur"] for r in runs[1:]) / 1e3 / timed_runs if len(runs) > 1 else float("nan")
    print(f"{name} {args.height}x{args.width}, {args.threads} threads, onnxruntime {ort.__version__}")
    print(f"mean run {mean_run_ms:.0f} ms; node time {total / 1e3 / timed_runs:.0f} ms per run")
    tables = [("op type", by_op), (f"module scope (depth {args.depth})", by_scope)]
    if args.nodes:
        tables.append(("node", by_node))
    for title, table in tables:
        top = sorted(table.items(), key=lambda kv: -kv[1])[: args.rows]
        width = max([48, *(len(k) for k, _ in top)])
        print(f"\n{title:<{width}} {'ms/run':>8} {'share':>7}")
        for key, micros in top:
            print(f"{key:<{width}} {micros / 1e3 / timed_runs:8.1f} {100 * micros / total:6.1f}%")


if __name__ == "__main__":
    main()
