"""``las2 rectify``: undistort and rectify unrectified pairs with a stereo calibration."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from las2.commands import rig
from las2.errors import InputError

NAME = "rectify"
HELP = "rectify unrectified stereo pairs with a calibration (OpenCV, ROS camera_info, KITTI raw)"
DESCRIPTION = """\
Undistort and rectify stereo pairs with a calibration, and check the result.

Writes OUTDIR/left/<name>.png and OUTDIR/right/<name>.png (8-bit RGB; pairs matched by file name, so
`las2 predict OUTDIR/left OUTDIR/right` runs on them), OUTDIR/calib.txt (the rectified pair in Middlebury
format: cam0/cam1 in px, baseline in mm, for `las2 predict --calib`), and OUTDIR/rectification.yaml (R1 R2 P1 P2 Q
as OpenCV FileStorage YAML). For every pair the median vertical offset of matched ORB features (refined to
sub-pixel) is printed before and after rectifying; above 1 px a warning says the calibration does not fit.

examples:
  las2 rectify raw/left.png raw/right.png --calib stereo.yaml -o rect
  las2 rectify 'cam_l/*.png' 'cam_r/*.png' --calib left_info.yaml --calib right_info.yaml -o rect
  las2 rectify image_02/data image_03/data --calib calib_cam_to_cam.txt -o rect --alpha 1
  las2 rectify --sbs 'zed/*.png' --calib zed.yaml -o rect --lines 32
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("left", help="left image, directory of left images, or glob (side-by-side frames with --sbs)")
    parser.add_argument("right", nargs="?", help="right image, directory of right images, or glob (none with --sbs)")
    parser.add_argument("-o", "--output-dir", required=True, help="output directory")
    group = parser.add_argument_group("calibration")
    rig.add_calibration_arguments(group, "--calib", required=True)
    parser.add_argument("--sbs", action="store_true", help=rig.SBS_HELP)
    parser.add_argument(
        "--lines",
        type=int,
        default=0,
        metavar="PX",
        help="also write OUTDIR/<name>_lines.png: unrectified and rectified pairs side by side with horizontal "
        "lines every PX pixels",
    )
    parser.add_argument(
        "--max-offset",
        type=float,
        default=None,
        metavar="PX",
        help="fail (exit 2, nothing written for that pair) when the rectified pair's median vertical offset is "
        "above PX (default: warn above 1 px)",
    )


def _uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.asarray(image, dtype=np.float32) + 0.5, 0, 255).astype(np.uint8)


def _save_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    from las2.atomic import atomic_write

    with atomic_write(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG", compress_level=3)


def lines_figure(
    left: np.ndarray, right: np.ndarray, left_rect: np.ndarray, right_rect: np.ndarray, step: int
) -> np.ndarray:
    """Unrectified pair over rectified pair (uint8), horizontal green lines every ``step`` px."""
    top = np.concatenate([_uint8(left), _uint8(right)], axis=1)
    bottom = np.concatenate([_uint8(left_rect), _uint8(right_rect)], axis=1)
    figure = np.concatenate([top, np.zeros((4, top.shape[1], 3), np.uint8), bottom], axis=0)
    figure[::step, :, :] = (0, 255, 0)
    return figure


def write_rectified_calibration(out_dir: Path, rectifier) -> list[Path]:
    """OUTDIR/calib.txt (Middlebury format) and OUTDIR/rectification.yaml (OpenCV FileStorage)."""
    from las2.atomic import atomic_write
    from las2.rig.calibration import _opencv_matrix_yaml

    k = rectifier.intrinsics
    w, h = rectifier.image_size
    cam0 = f"[{k.fx!r} 0 {k.cx!r}; 0 {k.fy!r} {k.cy!r}; 0 0 1]"
    cam1 = f"[{k.fx!r} 0 {k.cx + k.doffs!r}; 0 {k.fy!r} {k.cy!r}; 0 0 1]"
    calib_txt = (
        f"cam0={cam0}\ncam1={cam1}\ndoffs={k.doffs!r}\nbaseline={k.baseline * 1000.0!r}\nwidth={w}\nheight={h}\n"
    )
    yaml_text = "%YAML:1.0\n---\n" + f"image_size: [ {w}, {h} ]\nalpha: {rectifier.alpha!r}\n"
    yaml_text += f"baseline_m: {rectifier.baseline!r}\n"
    for name in ("R1", "R2", "P1", "P2", "Q"):
        yaml_text += _opencv_matrix_yaml(name, getattr(rectifier, name)) + "\n"
    paths = [out_dir / "calib.txt", out_dir / "rectification.yaml"]
    for path, text in zip(paths, (calib_txt, yaml_text), strict=True):
        with atomic_write(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return paths


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from las2.commands.common import check_number, output_names, prepare_output_dir
    from las2.rig import vertical_offset

    check_number(args.lines, "--lines", ge=0, unit="px")
    check_number(args.max_offset, "--max-offset", ge=0, unit="px")
    pairs = rig.expand_inputs(args.left, args.right, args.sbs)
    names = output_names(pairs)
    rectifier = rig.load_rectifier(args.calib, args)
    out_dir = prepare_output_dir(args.output_dir)
    rig.info(f"las2 rectify: {len(pairs)} pair(s); {rectifier.describe()}")
    written: list[Path] = []
    for (left_path, right_path), name in tqdm(
        list(zip(pairs, names, strict=True)), desc="rectify", unit="pair", disable=len(pairs) < 2
    ):
        left, right = rig.load_pair(left_path, right_path)
        left_rect, right_rect = rectifier.rectify(left, right)
        before, after = vertical_offset(left, right), vertical_offset(left_rect, right_rect)
        if args.max_offset is not None and not (math.isfinite(after.median) and after.median <= args.max_offset):
            raise InputError(
                f"{name}: the rectified pair has a vertical offset of {after} (limit --max-offset "
                f"{args.max_offset:g} px): the calibration does not fit these images"
            )
        rig.report_offset(before, after, name)
        paths = [out_dir / "left" / f"{name}.png", out_dir / "right" / f"{name}.png"]
        _save_png(paths[0], _uint8(left_rect))
        _save_png(paths[1], _uint8(right_rect))
        if args.lines:
            paths.append(out_dir / f"{name}_lines.png")
            _save_png(paths[-1], lines_figure(left, right, left_rect, right_rect, args.lines))
        written += paths
    written += write_rectified_calibration(out_dir, rectifier)
    if len(pairs) == 1:
        for path in written:
            print(path)
    return 0
