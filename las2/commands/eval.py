"""``las2 eval``: zero-shot evaluation on a benchmark under the reference protocol."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "eval"
HELP = "evaluate a model (or SGBM) on KITTI, ETH3D, Middlebury, DrivingStereo or your own pairs"
DESCRIPTION = """\
Evaluate a model on a benchmark's training split with ground truth, following the protocol of the
LAS reference evaluation (max_disp 192 px by default; predictions are not clipped):

  kitti2012, kitti2015    D1 (error > 3 px and > 5 %, pooled over all pixels) and EPE (mean over images),
                          on all pixels with ground truth (disp_occ)
  eth3d                   Bad 1.0 and EPE on non-occluded pixels (mask0nocc == 255), mean over images
  middlebury-{f,h,q}      Bad 2.0 and EPE on non-occluded pixels, mean over images
  drivingstereo-weather   D1 (pooled) and EPE (mean over images) per weather and overall, full resolution
  real-mix                the MiddEval3 Q, ETH3D and KITTI 2015 pairs under ROOT (ROOT/MiddEval3, ROOT/ETH3D,
                          ROOT/KITTI2015) plus scikit-image's Motorcycle, all with Bad 2.0 and EPE (non-occluded
                          pixels where a mask exists, else all with ground truth), mean over images
  folder                  your own pairs with ground truth, scored like real-mix: ROOT/<pair>/im0.png,
                          im1.png, disp0GT.pfm [, mask0nocc.png] (or left/, right/, disparity/ folders)

Writes results.json (every metric under both aggregations, counts, per-image rows), results.md (the
paper's table layout) and per_image.csv into --save-dir; --save-images adds colour-coded disparity and
error maps. --confidence also scores the confidence map by sparsification (remove the least confident
pixels first, EPE of the rest; AUC against the oracle and random removal; per image and mean over images;
in results.json, results.md, per_image.csv and sparsification.png when matplotlib is installed; SGBM's
confidence is its left-right check). --model sgbm runs the classical OpenCV baseline (needs las2[sgbm]);
--sgbm-range gt gives it each image's ground-truth disparity range (an oracle setting in its favour).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from las2.commands.common import add_model_arguments
    from las2.eval.protocol import PROTOCOLS

    parser.add_argument("--dataset", required=True, choices=sorted(PROTOCOLS), help="benchmark to evaluate")
    parser.add_argument(
        "--root",
        required=True,
        type=Path,
        help="dataset root folder (a wrong root prints the expected layout)",
    )
    add_model_arguments(parser)
    parser.add_argument("--onnx", default=None, help="evaluate an exported ONNX model through onnxruntime")
    parser.add_argument(
        "--sgbm-range",
        choices=("fixed", "gt"),
        default="fixed",
        help="SGBM search range: 0..max-disp (fixed) or each image's ground-truth range (gt)",
    )
    parser.add_argument(
        "--max-disp",
        type=float,
        default=192.0,
        help="score only d_gt below this (px, up to 1024); also SGBM's search range",
    )
    parser.add_argument("--save-dir", type=Path, default=None, help="output folder (default outputs/eval/…)")
    parser.add_argument("--save-images", action="store_true", help="also write disparity / error-map PNGs")
    parser.add_argument(
        "--confidence",
        action="store_true",
        help="also evaluate the confidence map (sparsification curve, AUC vs oracle and random removal)",
    )
    parser.add_argument("--limit", type=int, default=None, help="evaluate at most N images")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from las2.commands.common import (
        MAX_DISPARITY,
        build_matcher,
        check_model_options,
        check_number,
        prepare_output_dir,
    )
    from las2.errors import InputError
    from las2.eval.benchmark_sets import load_benchmark
    from las2.eval.protocol import get_protocol
    from las2.eval.result_files import markdown_tables, summary_text, write_all
    from las2.eval.runner import evaluate

    if args.limit is not None and args.limit < 1:
        raise InputError(f"--limit must be at least 1, got {args.limit}")
    check_model_options(args)
    check_number(args.max_disp, "--max-disp", gt=0, le=MAX_DISPARITY, unit="px")
    if args.save_dir is not None:
        prepare_output_dir(args.save_dir, flag="--save-dir")
    protocol = get_protocol(args.dataset, max_disp=args.max_disp)
    dataset = load_benchmark(args.dataset, args.root)
    matcher = build_matcher(args, max_disp=args.max_disp, sgbm_range=args.sgbm_range)
    model_name = getattr(matcher, "model_name", None) or args.model or "onnx"
    save_dir = args.save_dir
    if save_dir is None:  # a given --save-dir was checked before anything was loaded
        save_dir = Path("outputs") / "eval" / f"{model_name}_{args.dataset}"
        prepare_output_dir(save_dir, flag="--save-dir")
    result = evaluate(
        matcher,
        dataset,
        protocol,
        model_name=model_name,
        progress=not args.no_progress,
        save_images_to=save_dir / "images" if args.save_images else None,
        limit=args.limit,
        confidence=args.confidence,
    )
    result.info.update(
        {
            "root": str(args.root),
            "weights": getattr(matcher, "weights_description", None) or repr(matcher),
            "device": getattr(matcher, "device", "cpu"),
        }
    )
    doc = result.to_dict()
    paths = write_all(doc, save_dir)
    print(markdown_tables([doc]))
    if args.confidence:
        from las2.eval.confidence import confidence_markdown, write_sparsification_plot

        print(confidence_markdown(doc))
        plot = write_sparsification_plot(doc, save_dir / "sparsification.png")
        if plot is not None:
            paths["plot"] = plot
    print(summary_text(doc))
    if result.failures:
        for message in result.failures[:5]:
            print(f"las2 eval: failed: {message}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    if result.counts["evaluated"] == 0:
        print("las2: warning: no image with ground truth was evaluated", file=sys.stderr)
        return 1
    return 0
