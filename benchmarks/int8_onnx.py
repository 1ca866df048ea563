"""int8 through onnxruntime static quantisation: speed and accuracy against the fp32 graph, on your CPU.

The measurement behind "int8 is not offered" (docs/deployment.md §7). It exports the model's dynamic fp32
graph (``las2 export --dynamic``), then for each ``--scope`` quantises it with
``onnxruntime.quantization.quantize_static``: QDQ format, per-channel int8 weights, uint8 activations with
MinMax ranges calibrated on ``--calib-pairs`` real pairs from ``--calib`` (pair folders with ``im0.png`` and
``im1.png``, evenly spread over the sorted list, each fitted to ``--size``). Scopes, by the graph's node names:

- ``all``: every Conv, ConvTranspose and MatMul (the cost volume's correlation included);
- ``encoder_aggregation``: the feature network (``/fnet/``) and the cost aggregation (``/cost_agg/``), so the
  correlation, the soft-argmax and the upsampling stay float32;
- ``encoder``: the feature network only.

Reported per graph (fp32 and each int8 one):

- ``real-mix``: mean EPE and bad 2.0 of ``las2 eval --dataset real-mix --onnx GRAPH`` on ``--eval-root``, and
  their change against the fp32 graph (the bound for a low-precision path: EPE +0.02 px, bad 2.0 +0.2 points);
- ``mean_abs_diff_px`` / ``max_abs_diff_px``: the disparity against the fp32 graph's on those pairs;
- ``median_ms``: onnxruntime latency at ``--size`` on ``--threads`` threads, graphs alternating in each round
  (median of the rounds' medians); ``torch_optimized_ms`` is las2's fp32 fast path in the same rounds.

Usage::

    python benchmarks/int8_onnx.py --calib ../shared/data/unlabeled --eval-root ../shared/data
    python benchmarks/int8_onnx.py --calib DATA/unlabeled --eval-root DATA --scope encoder --rounds 3 --out q8

Needs ``pip install 'las2[onnx]'``. The quantised graphs are written into ``--out`` (default: a temporary
folder, removed at the end).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

QUANTISED_OPS = ("Conv", "ConvTranspose", "MatMul")
SCOPES: dict[str, tuple[str, ...] | None] = {
    "all": None,
    "encoder_aggregation": ("/fnet/", "/cost_agg/"),
    "encoder": ("/fnet/",),
}
"""Node-name prefixes each scope quantises (None: every node of :data:`QUANTISED_OPS`)."""


def excluded_nodes(nodes: Iterable[tuple[str, str]], scope: str) -> list[str]:
    """Names of the (name, op_type) nodes of a quantisable type that ``scope`` leaves in float32."""
    prefixes = SCOPES[scope]
    return [
        name for name, op in nodes if op in QUANTISED_OPS and prefixes is not None and not name.startswith(prefixes)
    ]


def calibration_pairs(root: Path, count: int) -> list[Path]:
    """``count`` pair folders (holding im0.png and im1.png) spread evenly over the sorted folders under ``root``."""
    folders = sorted(p.parent for p in root.glob("*/im0.png") if (p.parent / "im1.png").is_file())
    if len(folders) < count:
        raise SystemExit(f"--calib {root}: {len(folders)} pair folders with im0.png/im1.png, need {count}")
    picks = np.linspace(0, len(folders) - 1, count).round().astype(int)
    return [folders[i] for i in picks]


def calibration_inputs(folders: list[Path], size: tuple[int, int]) -> list[dict[str, np.ndarray]]:
    """The graph inputs of each pair folder: ``left``/``right`` 1×3×H×W float32 (0..255), fitted to ``size``."""
    height, width = size
    return [
        {"left": _fitted(f / "im0.png", height, width), "right": _fitted(f / "im1.png", height, width)} for f in folders
    ]


def _fitted(path: Path, height: int, width: int) -> np.ndarray:
    from las2.data import formats
    from las2.inference.image_input import to_rgb
    from las2.inference.sample import fit_to_size

    image = fit_to_size(to_rgb(formats.read_image(path)).astype(np.float32), height, width)
    return np.ascontiguousarray(image.transpose(2, 0, 1)[None])  # 1×3×H×W, 0..255


def quantise(fp32_graph: Path, out: Path, scope: str, calib: list[dict[str, np.ndarray]]) -> Path:
    """Write the ``scope`` int8 QDQ graph of ``fp32_graph`` to ``out``, calibrated on the ``calib`` inputs
    (:func:`calibration_inputs`)."""
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Pairs(CalibrationDataReader):
        def __init__(self) -> None:
            self.inputs = iter(calib)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.inputs, None)

    prepared = out.with_suffix(".pre.onnx")
    quant_pre_process(str(fp32_graph), str(prepared), skip_symbolic_shape=True)
    graph = onnx.load(str(prepared), load_external_data=False)
    exclude = excluded_nodes(((n.name, n.op_type) for n in graph.graph.node), scope)
    quantize_static(
        str(prepared),
        str(out),
        Pairs(),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        op_types_to_quantize=list(QUANTISED_OPS),
        nodes_to_exclude=exclude,
        calibrate_method=CalibrationMethod.MinMax,
    )
    prepared.unlink()
    return out


class _Recorder:
    """A matcher that passes ``predict`` through and keeps each disparity (in call order)."""

    def __init__(self, matcher: object) -> None:
        self.matcher = matcher
        self.disparities: list[np.ndarray] = []

    def predict(self, left: object, right: object) -> object:
        result = self.matcher.predict(left, right)
        self.disparities.append(result.disparity)
        return result


def evaluate_graph(path: Path, samples: list[dict], threads: int) -> tuple[dict[str, float], list[np.ndarray]]:
    """real-mix metrics of the graph at ``path`` on the loaded ``samples`` (as ``las2 eval --onnx``) and its
    disparity per pair."""
    from las2.eval.protocol import get_protocol
    from las2.eval.runner import evaluate
    from las2.inference.onnx import OnnxMatcher

    recorder = _Recorder(OnnxMatcher(path, threads=threads))
    result = evaluate(recorder, samples, get_protocol("real-mix"), progress=False)
    metrics = result.to_dict()["metrics"]
    return {"epe": float(metrics["epe"]), "bad2.0": float(metrics["bad2.0"])}, recorder.disparities


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="las2-s")
    parser.add_argument("--weights", default="default", help="checkpoint, or 'default' (the shipped weights)")
    parser.add_argument("--calib", type=Path, required=True, help="folder of pair folders (im0.png, im1.png)")
    parser.add_argument("--calib-pairs", type=int, default=8)
    parser.add_argument("--eval-root", type=Path, required=True, help="the real-mix root (las2 eval --root)")
    parser.add_argument("--scope", nargs="+", choices=sorted(SCOPES), default=["all", "encoder"])
    parser.add_argument("--size", type=int, nargs=2, default=(384, 1248), metavar=("H", "W"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--runs", type=int, default=3, help="timed runs per graph and round (after one warm-up)")
    parser.add_argument("--out", type=Path, default=None, help="keep the graphs here (default: a temporary folder)")
    args = parser.parse_args(argv)

    import torch

    import las2
    from las2.deploy.inference import optimize_for_inference
    from las2.deploy.onnx import export_onnx
    from las2.eval.benchmark_sets import load_benchmark
    from las2.eval.latency import cpu_name
    from las2.inference.onnx import OnnxMatcher

    torch.set_num_threads(args.threads)
    out = args.out or Path(tempfile.mkdtemp(prefix="las2-int8-"))
    out.mkdir(parents=True, exist_ok=True)
    try:
        model = las2.StereoMatcher(args.model, weights=args.weights, optimize=False).model.eval()
        graphs = {"fp32": export_onnx(model, out / "fp32.onnx", *args.size, dynamic=True, opset=17)}
        calib = calibration_pairs(args.calib, args.calib_pairs)
        calib_inputs = calibration_inputs(calib, args.size)  # read once, for every scope
        for scope in args.scope:
            graphs[f"int8_{scope}"] = quantise(graphs["fp32"], out / f"int8_{scope}.onnx", scope, calib_inputs)

        report: dict[str, object] = {
            "model": args.model,
            "cpu": cpu_name(),
            "threads": args.threads,
            "size": list(args.size),
            "calibration_pairs": [p.name for p in calib],
            "graphs": {},
        }
        samples = list(load_benchmark("real-mix", args.eval_root))  # read once, for every graph
        outputs = {}
        for name, path in graphs.items():
            metrics, outputs[name] = evaluate_graph(path, samples, args.threads)
            report["graphs"][name] = {"real_mix": metrics}
        base = report["graphs"]["fp32"]["real_mix"]
        for name in graphs:
            row = report["graphs"][name]
            row["delta_epe"] = round(row["real_mix"]["epe"] - base["epe"], 4)
            row["delta_bad2"] = round(row["real_mix"]["bad2.0"] - base["bad2.0"], 3)
            diffs = [np.abs(a - b) for a, b in zip(outputs[name], outputs["fp32"], strict=True)]
            row["mean_abs_diff_px"] = round(float(np.mean([d.mean() for d in diffs])), 4)
            row["max_abs_diff_px"] = round(float(max(d.max() for d in diffs)), 2)

        left, right = calib_inputs[0]["left"], calib_inputs[0]["right"]
        sessions = {name: OnnxMatcher(path, threads=args.threads).session for name, path in graphs.items()}
        fast = optimize_for_inference(model, inplace=True)
        left_t, right_t = torch.from_numpy(left), torch.from_numpy(right)
        runners = {name: (lambda s=s: s.run(None, {"left": left, "right": right})) for name, s in sessions.items()}
        runners["torch_optimized"] = lambda: fast(left_t, right_t)
        medians: dict[str, list[float]] = {name: [] for name in runners}
        with torch.inference_mode():
            for _ in range(args.rounds):
                for name, run in runners.items():
                    run()
                    times = []
                    for _ in range(args.runs):
                        start = time.perf_counter()
                        run()
                        times.append((time.perf_counter() - start) * 1000)
                    medians[name].append(statistics.median(times))
        for name in graphs:
            report["graphs"][name]["median_ms"] = round(statistics.median(medians[name]), 1)
            report["graphs"][name]["round_medians_ms"] = [round(t, 1) for t in medians[name]]
        report["torch_optimized_ms"] = round(statistics.median(medians["torch_optimized"]), 1)
        report["torch_optimized_round_medians_ms"] = [round(t, 1) for t in medians["torch_optimized"]]
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    json.dump(report, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
