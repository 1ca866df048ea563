"""``las2 predict``: disparity (and depth point clouds) for your own rectified pairs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from las2.commands import rig as rig_options
from las2.commands.common import (
    add_model_arguments,
    build_matcher,
    output_names,
    prepare_output_dir,
    resolve_pairs,
)
from las2.commands.predict_options import add_scale_arguments, check_predict_args
from las2.errors import InputError
from las2.outputs import OUTPUT_KINDS, colour_range, describe_colour_ranges, write_outputs

NAME = "predict"
HELP = "predict disparity for a rectified stereo pair, or for folders / globs of pairs"
DESCRIPTION = """\
Predict left-view disparity (pixels) for rectified stereo pairs.

LEFT and RIGHT are two image files, two directories (pairs matched by file name) or two quoted globs
(sorted, paired in order). Outputs go to OUTDIR as <name>_disp.pfm (float), <name>_disp.png (KITTI 16-bit,
value = disparity x 256), <name>_disp.npy, <name>_color.png (turbo), <name>_conf.png (confidence x 255) and
<name>.ply (binary point cloud in metres coloured by the left image; needs --calib or --fx/--fy/--cx/--cy/--baseline).

examples:
  las2 predict left.png right.png -o out --weights LAS2_M.pth
  las2 predict left.png right.png -o out --max-disp 400
  las2 predict 'cam0/*.png' 'cam1/*.png' -o out --save pfm,color --vmin 0 --vmax 120
  las2 predict im0.png im1.png --save ply --calib calib.txt --max-depth 20
  las2 predict raw_left.png raw_right.png --rectify stereo.yaml --save pfm,color,ply
  las2 predict --sbs 'zed/*.png' -o out
  las2 predict --video left.mp4 right.mp4 -o out --rectify stereo.yaml

A quicker start on the CPU: `pip install 'las2[onnx]'` and `las2 export --cache` once; then predict with the
shipped model runs its cached ONNX graph through onnxruntime without importing torch (the same disparities
within 1e-3 px; --runtime torch runs PyTorch).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("left", help="left image, directory of left images, or glob")
    parser.add_argument("right", nargs="?", help="right image, directory of right images, or glob (none with --sbs)")
    parser.add_argument("-o", "--output-dir", default="las2_out", help="output directory (default: las2_out)")
    add_model_arguments(parser)
    add_scale_arguments(parser)
    parser.add_argument("--onnx", default=None, help="run an exported ONNX model through onnxruntime instead")
    parser.add_argument(
        "--runtime",
        choices=("auto", "torch"),
        default="auto",
        help="auto: the shipped model's cached graph through onnxruntime, without importing torch, where "
        "`las2 export --cache` has made one and the options are the defaults (CPU, fp32); else PyTorch. "
        "torch: always PyTorch (default: auto)",
    )
    parser.add_argument(
        "--save",
        default="pfm,png16,color",
        help=f"comma-separated outputs among {','.join(OUTPUT_KINDS)} (default: pfm,png16,color)",
    )
    parser.add_argument(
        "--vmin",
        type=float,
        default=None,
        help="disparity (px) shown as the coldest colour (default: the 1st percentile of the valid disparities)",
    )
    parser.add_argument(
        "--vmax",
        type=float,
        default=None,
        help="disparity (px) shown as the hottest colour (default: the 99th percentile + 10 %% of the range; "
        "the range used is printed, so that a later run can repeat it)",
    )
    cam = parser.add_argument_group("point cloud (--save ply)")
    cam.add_argument("--calib", default=None, help="Middlebury/ETH3D calib.txt or KITTI calibration file")
    cam.add_argument("--fx", type=float, default=None, help="focal length x (px)")
    cam.add_argument("--fy", type=float, default=None, help="focal length y (px; default fx)")
    cam.add_argument("--cx", type=float, default=None, help="principal point x (px)")
    cam.add_argument("--cy", type=float, default=None, help="principal point y (px)")
    cam.add_argument("--baseline", type=float, default=None, help="baseline (metres)")
    cam.add_argument("--doffs", type=float, default=0.0, help="principal point offset cx_right - cx_left (px)")
    cam.add_argument("--max-depth", type=float, default=None, help="drop points farther than this (metres)")
    rig_options.add_predict_arguments(parser)


def parse_save(text: str) -> list[str]:
    kinds = [k.strip().lower() for k in text.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in OUTPUT_KINDS]
    if unknown or not kinds:
        raise InputError(
            f"unknown --save kind(s) {', '.join(unknown) or '(none)'}; choose from {','.join(OUTPUT_KINDS)}"
        )
    return kinds


def intrinsics_from_args(args: argparse.Namespace):
    """StereoIntrinsics from --calib or the explicit options; InputError when incomplete."""
    from las2.rig.camera import StereoIntrinsics, read_intrinsics

    if args.calib:
        return read_intrinsics(args.calib)
    missing = [n for n in ("fx", "cx", "cy", "baseline") if getattr(args, n) is None]
    if missing:
        raise InputError(
            "--save ply needs camera intrinsics: give --calib FILE or --fx --cx --cy --baseline "
            f"(missing: {', '.join('--' + m for m in missing)})"
        )
    return StereoIntrinsics(args.fx, args.fy or args.fx, args.cx, args.cy, args.baseline, args.doffs)


def describe_max_disp(max_disp: float, matcher) -> str:
    """The scale ``--max-disp`` picks for ``matcher`` (whose range is its ``max_disparity``, px), in words."""
    from las2.commands.predict_options import MODEL_RANGE
    from las2.inference.scaling import resolve_scale

    limit = float(getattr(matcher, "max_disparity", MODEL_RANGE))
    scale = resolve_scale(None, max_disp, limit)
    if scale == 1.0:
        return f"--max-disp {max_disp:g} px fits the model's {limit:g} px: full size (scale 1)"
    return (
        f"--max-disp {max_disp:g} px: running at scale {scale:.4g} (the pair resized to {scale:.4g}x its size, so "
        f"that {max_disp:g} px becomes the model's {limit:g} px; the disparity is returned at full size)"
    )


def _check_first_image(args: argparse.Namespace, intrinsics, left_path: Path) -> None:
    """The first image's size (from its header, before any model is loaded) against the calibration and the
    scale, and a warning for a very large one (:func:`las2.commands.predict_options.warn_if_large`); other pairs
    are checked as they are read."""
    from PIL import Image

    from las2.commands.predict_options import MODEL_RANGE, warn_if_large
    from las2.inference.image_input import too_large_message
    from las2.inference.scaling import resolve_scale, scaled_size

    try:
        with Image.open(left_path) as image:
            width, height = image.size
    except Image.DecompressionBombError:
        raise InputError(too_large_message(left_path)) from None
    except Exception:  # not a PIL-readable file (e.g. .npy): the pair loop checks it after reading
        return
    if intrinsics is not None:
        intrinsics.check_image_size(height, width, source=args.calib or "the camera options")
    if height >= 32 and width >= 32:
        scale = resolve_scale(args.scale, args.max_disp, MODEL_RANGE)
        scaled_size(height, width, scale)
        warn_if_large(height, width, scale)


class _Prefetch:
    """``fn(job)`` started in a daemon thread now; :meth:`result` waits for it and returns its value or raises its
    exception."""

    def __init__(self, fn, job) -> None:
        import threading

        self._value: tuple | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(fn, job), daemon=True, name="las2-prefetch")
        self._thread.start()

    def _run(self, fn, job) -> None:
        try:
            self._value = fn(job)
        except BaseException as exc:  # re-raised by result() in the thread that asks
            self._error = exc

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value


def run(args: argparse.Namespace) -> int:
    import time
    import warnings

    from PIL import Image

    from las2.inference.image_input import check_pair, to_rgb

    # PIL's own large-image warning is replaced by las2's, which says the memory and --scale (_check_first_image)
    warnings.filterwarnings("ignore", category=Image.DecompressionBombWarning)
    kinds = parse_save(args.save)
    check_predict_args(args)
    rig = rig_options.from_args(args)  # --rectify / --sbs / --video (las2/commands/rig.py), else None
    if rig is not None and args.video:
        return rig.run_video(args, build_matcher)
    intrinsics = intrinsics_from_args(args) if "ply" in kinds and (rig is None or rig.rectifier is None) else None
    pairs = rig.resolve_pairs(args.left, args.right) if rig is not None else resolve_pairs(args.left, args.right)
    names = output_names(pairs)
    if rig is None:  # a side-by-side frame or an unrectified image is checked once split or rectified
        _check_first_image(args, intrinsics, pairs[0][0])
    out_dir = prepare_output_dir(args.output_dir)

    def read(job):  # reader thread (the first pair: while the model loads): decode, split, rectify, check
        left_path, right_path, name = job
        if rig is not None:
            left_rgb, right_rgb = rig.load(left_path, right_path, name)
        else:
            left_rgb, right_rgb = to_rgb(left_path, keep_uint8=True), to_rgb(right_path, keep_uint8=True)
            check_pair(left_rgb, right_rgb)
        if intrinsics is not None:
            intrinsics.check_image_size(*left_rgb.shape[:2], source=args.calib or "the camera options")
        return left_rgb, right_rgb

    jobs = [(lp, rp, name) for (lp, rp), name in zip(pairs, names, strict=True)]
    first = _Prefetch(read, jobs[0]) if rig is None else None  # decoding releases the GIL: it overlaps the loading
    # a bounded heap keeps memory flat over many pairs; for one, its compacted first call only costs time
    matcher = build_matcher(args, heap="bounded" if len(pairs) > 1 else "system")
    print(
        f"las2 predict: {len(pairs)} pair(s), model {getattr(matcher, 'model_name', 'onnx')}, "
        f"weights: {getattr(matcher, 'weights_description', '-')}",
        file=sys.stderr,
    )
    if args.max_disp is not None:
        print(f"las2 predict: {describe_max_disp(args.max_disp, matcher)}", file=sys.stderr)
    confidence = "conf" in kinds  # computed only when it is written

    def infer(pair):  # the calling thread, which owns the model
        return matcher.predict(pair[0], pair[1], scale=args.scale, max_disp=args.max_disp, confidence=confidence)

    ranges: list[tuple[float, float]] = []  # the colour range of each pair written, px

    def write(job, pair, result):  # writer thread
        vmin, vmax = args.vmin, args.vmax
        if "color" in kinds and rig is None:
            vmin, vmax = colour_range(result.disparity, vmin=vmin, vmax=vmax)
            ranges.append((vmin, vmax))
        if rig is not None:
            written = rig.write(out_dir, job[2], kinds, result, pair[0], args, intrinsics)
        else:

            def write_kinds(some: list[str]) -> list[Path]:
                return write_outputs(
                    out_dir,
                    job[2],
                    some,
                    result.disparity,
                    result.confidence,
                    pair[0],
                    intrinsics,
                    vmin,
                    vmax,
                    args.max_depth,
                )

            if len(pairs) == 1 and len(kinds) > 1:  # nothing else runs now: one thread a file (zlib frees the GIL)
                from concurrent.futures import ThreadPoolExecutor

                with ThreadPoolExecutor(len(kinds)) as pool:
                    written = [path for paths in pool.map(write_kinds, ([k] for k in kinds)) for path in paths]
            else:
                written = write_kinds(kinds)
        if len(pairs) == 1:
            for path in written:
                print(path)

    from las2.inference.pipeline import run_pipeline

    def read_job(job):
        return first.result() if first is not None and job is jobs[0] else read(job)

    start = time.perf_counter()
    if len(jobs) == 1:
        run_pipeline(jobs, read_job, infer, write)
    else:
        from tqdm import tqdm

        with tqdm(total=len(jobs), desc="las2 predict", unit="pair", disable=not sys.stderr.isatty()) as bar:
            run_pipeline(jobs, read_job, infer, write, progress=bar.update)
        seconds = time.perf_counter() - start
        print(
            f"las2 predict: {len(jobs)} pairs in {seconds:.1f} s, {len(jobs) / seconds:.2f} pairs/s "
            "(model loading not included)",
            file=sys.stderr,
        )
    if ranges:
        fixed = args.vmin is not None and args.vmax is not None
        print(f"las2 predict: {describe_colour_ranges(ranges, fixed)}", file=sys.stderr)
    return 0
