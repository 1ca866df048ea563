"""``las2 predict``'s scale options and the checks of its numeric options, run before any model is loaded."""

from __future__ import annotations

import argparse

from las2.commands.common import check_model_options, check_number
from las2.errors import InputError
from las2.inference.scaling import MIN_SCALE

MODEL_RANGE = 192.0  # px: the disparity range of the LAS2 models (and of SGBM's default search)
LARGE_IMAGE_MPX = 40.0
"""Megapixels (of the image the model runs on) above which ``las2 predict`` warns about memory and time."""
BYTES_PER_PIXEL = 105
"""Peak memory of one LAS2-S fp32 prediction per input pixel (bytes; measured in docs/deployment.md, "One pair,
start to exit"), for the estimate in the large-image warning. Larger models need more."""


def add_scale_arguments(parser: argparse.ArgumentParser) -> None:
    """--scale and --max-disp."""
    group = parser.add_argument_group("large disparities")
    group.add_argument(
        "--scale",
        type=float,
        default=None,
        help=f"run on the pair resized by this factor ({MIN_SCALE:g}..1) and rescale the disparity to the input "
        "resolution (for disparities above the model's 192 px)",
    )
    group.add_argument(
        "--max-disp",
        type=float,
        default=None,
        help=f"largest disparity in the scene (px, up to {MODEL_RANGE / MIN_SCALE:g}); picks --scale so that it "
        "fits the model's 192 px",
    )


def warn_if_large(height: int, width: int, scale: float = 1.0) -> bool:
    """Warn (one ``las2: warning:`` line) when a height×width image, resized by ``scale``, has more than
    :data:`LARGE_IMAGE_MPX` megapixels: its size, the memory it needs (:data:`BYTES_PER_PIXEL`) and the
    ``--scale`` that brings it under the bound. Returns whether it warned."""
    import math
    import warnings

    pixels = height * width * scale * scale
    if pixels <= LARGE_IMAGE_MPX * 1e6:
        return False
    fit = math.floor(100 * math.sqrt(LARGE_IMAGE_MPX * 1e6 / (height * width))) / 100
    at = f" at scale {scale:.3g}" if scale != 1.0 else ""
    warnings.warn(
        f"the pair is {width}×{height} px ({height * width / 1e6:.0f} Mpx){at}: predicting it needs about "
        f"{pixels * BYTES_PER_PIXEL / 1e9:.1f} GB of memory with LAS2-S (more with larger models) and minutes on "
        f"a CPU; --scale {max(fit, MIN_SCALE):g} runs it at {LARGE_IMAGE_MPX:g} Mpx and returns the disparity at "
        "full size",
        stacklevel=2,
    )
    return True


def check_predict_args(args: argparse.Namespace) -> None:
    """Refuse nonsense numbers (one :class:`InputError` each), before inputs are read or models loaded."""
    check_model_options(args)
    if args.scale is not None and args.max_disp is not None:
        raise InputError("give --scale or --max-disp, not both")
    check_number(args.scale, "--scale", ge=MIN_SCALE, le=1.0)
    check_number(args.max_disp, "--max-disp", gt=0, le=MODEL_RANGE / MIN_SCALE, unit="px")
    for flag in ("vmin", "vmax", "cx", "cy", "doffs"):
        check_number(getattr(args, flag), f"--{flag}")
    if args.vmin is not None and args.vmax is not None and args.vmin >= args.vmax:
        raise InputError(f"--vmin ({args.vmin:g}) must be below --vmax ({args.vmax:g})")
    check_number(args.fx, "--fx", gt=0, unit="px")
    check_number(args.fy, "--fy", gt=0, unit="px")
    check_number(args.baseline, "--baseline", gt=0, unit="m")
    check_number(args.max_depth, "--max-depth", gt=0, unit="m")
    if args.calib and any(getattr(args, n) is not None for n in ("fx", "fy", "cx", "cy", "baseline")):
        raise InputError("give --calib or --fx/--fy/--cx/--cy/--baseline, not both")
