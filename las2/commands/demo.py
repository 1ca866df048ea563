"""``las2 demo``: an offline end-to-end run on an embedded real pair with ground truth."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "demo"
HELP = "run on an embedded real stereo pair (Middlebury Motorcycle) and score it against ground truth"
DESCRIPTION = """\
Runs without arguments or network: predicts disparity for the Middlebury 2014 Motorcycle pair that ships with
scikit-image (skimage.data.stereo_motorcycle, 741x500, dense ground truth), writes disparity, colour and
confidence images, and prints EPE and bad-2.0 against the ground truth, saying which weights were used.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output-dir", default="las2_demo", help="output directory (default: las2_demo)")
    parser.add_argument(
        "--model", default=None, help="model (default: the --weights checkpoint's variant, else the shipped model)"
    )
    parser.add_argument("--weights", default="default", help="checkpoint to use instead of the shipped weights")
    parser.add_argument("--device", default="auto", help="cpu, cuda, cuda:N, mps or auto")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch, at least 1")


def run(args: argparse.Namespace) -> int:
    import time
    import warnings

    from las2.commands.common import build_matcher, check_model_options, prepare_output_dir
    from las2.eval.benchmark_sets import skimage_motorcycle_sample
    from las2.eval.metrics import bad, epe
    from las2.outputs import colour_range, write_outputs

    check_model_options(args)
    prepare_output_dir(args.output_dir)
    pair = skimage_motorcycle_sample()
    left, right, gt, valid = pair["left"], pair["right"], pair["disparity"], pair["valid"]
    with warnings.catch_warnings():  # an untrained model is said below, in the weights line
        warnings.simplefilter("ignore")
        matcher = build_matcher(args)  # on the CPU it bounds the heap (StereoMatcher's default)
    random_weights = matcher.weights_description.startswith("random")
    print(f"model:   {matcher.model_name} on {matcher.device}")
    print(f"weights: {matcher.weights_description}")
    if random_weights:
        print("         (untrained: the numbers below show the pipeline runs, not the model's accuracy)")
    start = time.perf_counter()
    result = matcher.predict(left, right)
    elapsed = time.perf_counter() - start
    out_dir = Path(args.output_dir)
    vmin, vmax = colour_range(gt, valid)  # the ground truth's colour range
    written = write_outputs(
        out_dir,
        "motorcycle",
        ["pfm", "color", "conf"],
        result.disparity,
        result.confidence,
        vmin=vmin,
        vmax=vmax,
    )
    print(f"pair:    Middlebury 2014 Motorcycle (scikit-image), {left.shape[1]}x{left.shape[0]}, {elapsed:.2f} s")
    print(f"EPE:     {epe(result.disparity, gt, valid):.3f} px")
    print(f"bad-2.0: {bad(result.disparity, gt, valid, 2.0):.2f} %  (over {int(valid.sum())} pixels with ground truth)")
    for path in written:
        print(f"wrote    {path}")
    sys.stdout.flush()
    return 0
