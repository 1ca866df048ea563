"""``las2 export``: write a model to ONNX and check it with onnxruntime against PyTorch."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from las2.commands.common import MODELS, model_names, names_text

NAME = "export"
HELP = "export a model to ONNX (checked with onnxruntime against PyTorch)"
DESCRIPTION = """\
Export LAS2-S/M/L/H to ONNX with the stock torch exporter. The graph takes left/right float32 Bx3xHxW RGB in
0..255 (H, W multiples of 32) and returns disparity (px) and confidence ([0, 1]), both Bx1xHxW, as
model.infer does. LAS2-H is exported at a fixed iteration count (--iters, default 4).

Every export is checked: onnxruntime runs the graph on a real pair (the embedded Middlebury Motorcycle pair,
resized and cropped to the export size, or --left/--right) and the disparity must match PyTorch within
--tolerance (default 1e-3 px in fp32, 1 px with --fp16). A dynamic graph is checked at two sizes. Nothing is
written when the check fails.

examples:
  las2 export --model las2-s --weights LAS2_S.pth -o las2_s.onnx
  las2 export --model las2-h --weights LAS2_H.pth --iters 4 --opset 17 -o las2_h_384x1248.onnx
  las2 export --model las2-m --weights LAS2_M.pth --dynamic -o las2_m_dynamic.onnx
  las2 predict left.png right.png --onnx las2_s.onnx
  las2 export --cache          # then `las2 predict` runs the shipped model without importing torch
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model",
        default=None,
        help=f"{MODELS} (default: the --weights checkpoint's variant, else the shipped model)",
    )
    parser.add_argument(
        "--weights",
        default="default",
        help="checkpoint (.safetensors/.pth), 'hf:<owner>/<repo>/<file>', 'default' (shipped weights) or 'random'",
    )
    parser.add_argument("-o", "--output", default=None, type=Path, help="output .onnx file (or --cache)")
    parser.add_argument(
        "--cache",
        action="store_true",
        help="export the shipped model's dynamic graph into las2's cache instead of -o, where `las2 predict` "
        "runs it through onnxruntime without importing torch (needs the default --weights)",
    )
    parser.add_argument("--height", type=int, default=384, help="input height, multiple of 32 (default 384)")
    parser.add_argument("--width", type=int, default=1248, help="input width, multiple of 32 (default 1248)")
    parser.add_argument(
        "--dynamic",
        action="store_true",
        help="symbolic batch/height/width (height 64..4096, width 192..8192, multiples of 32); "
        "--height/--width then give the traced and checked size",
    )
    parser.add_argument("--opset", type=int, default=18, help="ONNX opset, 16..23 (default 18; 17 for TensorRT 8.x)")
    parser.add_argument("--fp16", action="store_true", help="float16 weights and activations (fp32 inputs/outputs)")
    parser.add_argument("--iters", type=int, default=None, help="LAS2-H GRU iterations baked in (default 4)")
    parser.add_argument(
        "--exporter",
        choices=("auto", "dynamo", "torchscript"),
        default="auto",
        help="torch.onnx.export backend: dynamo (opset >= 18), torchscript (opset 16-20), or auto "
        "(torchscript up to opset 20: faster graphs in onnxruntime; else dynamo)",
    )
    parser.add_argument("--left", default=None, help="left image of the check pair (default: embedded pair)")
    parser.add_argument("--right", default=None, help="right image of the check pair")
    parser.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="max abs disparity difference in px (default 1e-3; fp16: 1)",
    )
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch and onnxruntime")


def run(args: argparse.Namespace) -> int:
    from las2.commands.common import check_model_options, check_number, prepare_output_file
    from las2.deploy.onnx import (
        DYNAMIC_WIDTH,
        FIXED_HEIGHT,
        FIXED_WIDTH,
        FP16_TOLERANCE,
        FP32_TOLERANCE,
        MAX_OPSET,
        MIN_OPSET,
        compare_onnx,
        export_onnx,
    )
    from las2.errors import InputError, Las2Error
    from las2.inference.sample import sample_pair
    from las2.outputs import atomic_write

    check_model_options(args)
    check_number(args.tolerance, "--tolerance", ge=0, unit="px")
    check_number(args.opset, "--opset", ge=MIN_OPSET, le=MAX_OPSET)
    check_number(args.height, "--height", ge=FIXED_HEIGHT[0], le=FIXED_HEIGHT[1], unit="px")
    check_number(args.width, "--width", ge=FIXED_WIDTH[0], le=FIXED_WIDTH[1], unit="px")
    from las2.inference.classical import is_classical

    if is_classical(args.model):
        raise InputError(f"las2 export supports {names_text(model_names(), 'and')}, not {args.model}")
    if args.cache:
        if args.output is not None:
            raise InputError("--cache writes into las2's cache; drop -o")
        if args.weights != "default" or args.fp16 or args.iters is not None:
            raise InputError("--cache keeps the shipped weights in fp32; for other weights or --fp16 export with -o")
        args.dynamic = True
    elif args.output is None:
        raise InputError("give the output file with -o FILE.onnx, or --cache")
    elif args.output.suffix.lower() != ".onnx":
        raise InputError(f"the output file must end in .onnx, got {args.output}")
    else:
        prepare_output_file(args.output)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    # the plain model: export writes its own graph (optimize=False keeps the module the exporters trace)
    from las2.inference.matchers import build_matcher
    from las2.models.registry import is_iterative

    matcher = build_matcher(args.model, weights=args.weights, device="cpu", optimize=False)
    name, model = matcher.model_name, matcher.model
    if args.iters is not None and not is_iterative(model):
        raise InputError(f"--iters applies to iterative models such as las2-h only ({name} is feed-forward)")
    iters = args.iters
    tolerance = args.tolerance if args.tolerance is not None else (FP16_TOLERANCE if args.fp16 else FP32_TOLERANCE)
    sizes = [(args.height, args.width)]
    if args.dynamic:  # a second, different size proves the graph is really dynamic
        sizes.append((args.height + 64, max(DYNAMIC_WIDTH[0], args.width - 64)))
    print(
        f"las2 export: {name} (weights: {matcher.weights_description}), "
        f"{'dynamic' if args.dynamic else f'{args.height}x{args.width}'}, opset {args.opset}, "
        f"{'fp16' if args.fp16 else 'fp32'}" + (f", {iters} iterations" if iters else ""),
        file=sys.stderr,
    )

    def write_checked(path: Path) -> None:
        export_onnx(
            model,
            path,
            args.height,
            args.width,
            dynamic=args.dynamic,
            opset=args.opset,
            fp16=args.fp16,
            iters=iters,
            exporter=args.exporter,
        )
        pair = "embedded Motorcycle pair" if args.left is None else f"{args.left}, {args.right}"
        for height, width in sizes:
            left, right = sample_pair(height, width, args.left, args.right)
            check = compare_onnx(path, model, left, right, iters=iters, threads=args.threads)
            status = "ok" if check.passed(tolerance) else "FAILED"
            print(
                f"las2 export: check {height}x{width} ({pair}): onnxruntime vs PyTorch fp32: max |dd| = "
                f"{check.disparity_max_abs:.3g} px, mean {check.disparity_mean_abs:.3g} px, confidence max "
                f"{check.confidence_max_abs:.3g} -> {status} (tolerance {tolerance:g} px)",
                file=sys.stderr,
            )
            if not check.passed(tolerance):
                raise Las2Error(
                    f"the ONNX graph differs from PyTorch by {check.disparity_max_abs:.3g} px at "
                    f"{height}x{width} (tolerance {tolerance:g} px); {args.output or 'the cache'} was not written"
                )

    if args.cache:
        from las2.inference.graph_cache import store_cached_graph
        from las2.models.pretrained import default_weights

        shipped = default_weights(name)
        if shipped is None:
            raise InputError(f"no trained weights ship with las2 for {name}: --cache stores the shipped model only")
        args.output = store_cached_graph(name, shipped, write_checked)
    else:
        with atomic_write(args.output) as tmp:
            write_checked(tmp)
    size_mb = args.output.stat().st_size / 1e6
    print(f"las2 export: wrote {args.output} ({size_mb:.1f} MB)", file=sys.stderr)
    print(args.output)
    return 0
