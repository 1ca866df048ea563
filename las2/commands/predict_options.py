"""``las2 predict``'s scale options and the checks of its numeric options, run before any model is loaded."""

from __future__ import annotations

import argparse

from las2.commands.common import check_model_options, check_number
from las2.errors import InputError
from las2.inference.scaling import MIN_SCALE

MODEL_RANGE = 192.0  # px: the disparity range of the LAS2 models (and of SGBM's default search)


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
