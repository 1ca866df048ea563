"""Real-rig options shared by ``las2 predict`` and ``las2 rectify``: calibration, side-by-side frames, video.

``las2 predict`` keeps its own loop; :func:`from_args` gives it a :class:`RigPipeline` (or None when no rig option
is used) that resolves the inputs, loads and rectifies each pair, writes outputs in the requested frame, and runs
the video mode.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError

SBS_HELP = (
    "side-by-side input: each LEFT is one frame (give no RIGHT) whose left half is the left view and right half the "
    "right view, so a W×H frame gives two (W/2)×H views (full views at half the frame width, as ZED cameras write "
    "them; a squeezed half-SBS film gives disparities in half-width pixels); W must be even"
)
FRAME_KINDS = ("pfm", "npy", "png16")
SUSPICIOUS_BASELINE = 5.0  # metres


def warn(message: str) -> None:
    """A ``las2: warning: …`` line on stderr."""
    print(f"las2: warning: {message}", file=sys.stderr)


def info(message: str) -> None:
    print(message, file=sys.stderr)


def add_calibration_arguments(group: Any, flag: str, required: bool = False) -> None:
    """``flag`` (repeatable calibration file), ``--alpha``, ``--calib-units``, ``--kitti-cameras``."""
    group.add_argument(
        flag,
        action="append",
        metavar="FILE",
        required=required,
        help="stereo calibration of the unrectified cameras: OpenCV YAML/JSON (K1 D1 K2 D2 R T + image size), "
        "ROS camera_info (give the flag twice: left then right file, or one file with left/right entries), or a "
        "KITTI raw calib_cam_to_cam.txt",
    )
    group.add_argument(
        "--alpha",
        type=float,
        default=0.0,
        help="rectification scaling: 0 = crop to pixels valid in both views (default), 1 = keep every source "
        "pixel (black borders), in between blends",
    )
    group.add_argument(
        "--calib-units",
        choices=("m", "cm", "mm"),
        default="m",
        help="unit of T in an OpenCV/ROS calibration (the target's square size unit; default m)",
    )
    group.add_argument(
        "--kitti-cameras",
        default="2,3",
        metavar="A,B",
        help="KITTI raw cameras forming the pair (default 2,3 colour; 0,1 grey)",
    )


def load_rectifier(files: list[str], args: argparse.Namespace) -> Any:
    """A :class:`las2.rig.StereoRectifier` from the calibration options."""
    from las2.rig import StereoRectifier, read_calibration

    if len(files) > 2:
        raise InputError(f"at most two calibration files (ROS left + right), got {len(files)}")
    try:
        cameras = tuple(int(c) for c in str(args.kitti_cameras).split(","))
    except ValueError:
        cameras = ()
    if len(cameras) != 2:
        raise InputError(f"--kitti-cameras takes two camera numbers like 2,3, got {args.kitti_cameras!r}")
    calib = read_calibration(
        files[0], files[1] if len(files) == 2 else None, units=args.calib_units, kitti_cameras=cameras
    )
    rectifier = StereoRectifier(calib, alpha=args.alpha)
    if rectifier.baseline > SUSPICIOUS_BASELINE:
        warn(
            f"baseline is {rectifier.baseline:.1f} m; if T in {files[0]} is in millimetres or centimetres, pass "
            "--calib-units mm (or cm)"
        )
    return rectifier


def report_offset(before: Any, after: Any, name: str) -> None:
    """Print the vertical offsets measured before/after rectification; warn above 1 px."""
    info(f"{name}: vertical offset {before.median:.2f} px before rectifying, {after}")
    problem = after.problem(name)
    if problem is not None:
        warn(problem)


def expand_inputs(left: str, right: str | None, sbs: bool) -> list[tuple[Path, Path | None]]:
    """Pairs of files (or side-by-side files paired with None) from file / directory / glob arguments."""
    from las2.commands.common import _expand, resolve_pairs

    if not sbs:
        if right is None:
            raise InputError("RIGHT is missing (give LEFT and RIGHT, or --sbs for side-by-side frames)")
        return list(resolve_pairs(left, right))
    if right is not None:
        raise InputError("with --sbs give only LEFT (side-by-side frames), not LEFT and RIGHT")
    files = _expand(left)
    if not files:
        raise InputError(f"no files match {left}")
    for p in files:
        if not p.is_file():
            raise InputError(f"no such file: {p}")
    return [(p, None) for p in files]


def load_pair(left: Path, right: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """RGB float32 views of one pair (split when ``right`` is None: a side-by-side frame), at least 32 px a side."""
    from las2.inference.image_input import MIN_SIDE, check_pair, load_image
    from las2.rig.video import split_side_by_side

    if right is None:
        try:
            left_rgb, right_rgb = split_side_by_side(load_image(left))
        except InputError as exc:
            raise InputError(f"{left}: {exc}") from exc
        left_rgb, right_rgb = np.ascontiguousarray(left_rgb), np.ascontiguousarray(right_rgb)
    else:
        left_rgb, right_rgb = load_image(left), load_image(right)
    check_pair(left_rgb, right_rgb)
    h, w = left_rgb.shape[:2]
    if h < MIN_SIDE or w < MIN_SIDE:
        raise InputError(f"{left}: views are {h}×{w} px; LAS2 needs at least {MIN_SIDE} px in each dimension")
    return left_rgb, right_rgb


# ----------------------------------------------------------------------------------------------------------
# las2 predict
# ----------------------------------------------------------------------------------------------------------


def add_predict_arguments(parser: argparse.ArgumentParser) -> None:
    """The real-rig option group of ``las2 predict``."""
    g = parser.add_argument_group("real rigs: unrectified pairs, side-by-side frames, video (needs las2[video])")
    add_calibration_arguments(g, "--rectify")
    g.add_argument(
        "--unrectify",
        action="store_true",
        help="with --rectify: warp disparity/confidence outputs back onto the unrectified left image (values stay "
        "rectified-frame disparities; pixels outside the rectified view are holes: NaN in pfm/npy, 0 in png16, "
        "black in color); the PLY stays in the rectified left camera frame",
    )
    g.add_argument("--sbs", action="store_true", help=SBS_HELP)
    g.add_argument(
        "--video",
        action="store_true",
        help="LEFT and RIGHT are videos (or LEFT one side-by-side video with --sbs): writes a turbo colour disparity "
        "video OUTDIR/<name>_disp.mp4 (--save does not apply; see --frames)",
    )
    g.add_argument(
        "--video-out", default=None, metavar="PATH", help="disparity video path (.mp4, .avi, or .mkv for lossless FFV1)"
    )
    g.add_argument(
        "--frames", default=None, metavar="KINDS", help="with --video: per-frame outputs among pfm,npy,png16"
    )
    g.add_argument(
        "--per-frame-range",
        action="store_true",
        help="with --video: colour each frame by its own range (flickers); default: a range fixed from the first "
        "frame (1st-99th percentile + 10%%) or --vmin/--vmax",
    )
    g.add_argument(
        "--max-frames", type=int, default=None, metavar="N", help="with --video: stop after this many frame pairs"
    )


def wanted(args: argparse.Namespace) -> bool:
    return bool(args.rectify or args.sbs or args.video or args.unrectify or args.right is None)


class RigPipeline:
    """What ``las2 predict`` does differently for real rigs (see :func:`from_args`)."""

    def __init__(self, args: argparse.Namespace) -> None:
        if args.unrectify and not args.rectify:
            raise InputError("--unrectify needs --rectify CALIB")
        if args.rectify and (args.calib or args.fx is not None or args.baseline is not None):
            raise InputError(
                "--rectify gives the camera for the point cloud (its Q matrix and baseline); "
                "drop --calib/--fx/--baseline"
            )
        if not args.video and (args.frames or args.video_out or args.max_frames is not None):
            raise InputError("--frames, --video-out and --max-frames need --video")
        self.args = args
        self.sbs = bool(args.sbs)
        self.unrectify = bool(args.unrectify)
        self.rectifier = load_rectifier(args.rectify, args) if args.rectify else None
        self._checked = False

    @property
    def intrinsics(self) -> Any:
        """Rectified-pair intrinsics for the point cloud (None without --rectify)."""
        return self.rectifier.intrinsics if self.rectifier is not None else None

    def resolve_pairs(self, left: str, right: str | None) -> list[tuple[Path, Path | None]]:
        return expand_inputs(left, right, self.sbs)

    def prepare(self, left_rgb: np.ndarray, right_rgb: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Rectify (when asked); the first pair's vertical offset is measured and reported."""
        if self.rectifier is None:
            return left_rgb, right_rgb
        from las2.rig import vertical_offset

        left_rect, right_rect = self.rectifier.rectify(left_rgb, right_rgb)
        if not self._checked:
            self._checked = True
            info(f"las2: {self.rectifier.describe()}")
            report_offset(vertical_offset(left_rgb, right_rgb), vertical_offset(left_rect, right_rect), name)
        return left_rect, right_rect

    def load(self, left: Path, right: Path | None, name: str = "pair") -> tuple[np.ndarray, np.ndarray]:
        """The pair to match: loaded, split (--sbs) and rectified (--rectify)."""
        return self.prepare(*load_pair(left, right), name)

    def write(
        self,
        out_dir: Path,
        name: str,
        kinds: list[str],
        result: Any,
        left_rgb: np.ndarray,
        args: argparse.Namespace,
        intrinsics: Any = None,
    ) -> list[Path]:
        """``las2 predict``'s outputs for one pair, in the unrectified left frame with --unrectify (PLY excepted).

        The PLY uses the rectification's intrinsics (from Q) with --rectify, else ``intrinsics``."""
        from las2.outputs import write_outputs

        disparity, confidence = result.disparity, result.confidence
        if self.rectifier is not None:
            intrinsics = self.intrinsics
        if not self.unrectify:
            return write_outputs(
                out_dir, name, kinds, disparity, confidence, left_rgb, intrinsics, args.vmin, args.vmax, args.max_depth
            )
        rect = self.rectifier
        image_kinds = [k for k in kinds if k != "ply"]
        written = write_outputs(
            out_dir,
            name,
            image_kinds,
            rect.unrectify_disparity(disparity),
            None if confidence is None else rect.unrectify_disparity(confidence),
            None,
            None,
            args.vmin,
            args.vmax,
        )
        if "ply" in kinds:
            written += write_outputs(
                out_dir, name, ["ply"], disparity, None, left_rgb, intrinsics, max_depth=args.max_depth
            )
        return written

    def run_video(self, args: argparse.Namespace, build_matcher: Callable[[argparse.Namespace], Any]) -> int:
        """``las2 predict --video``: a colour disparity video (+ per-frame files), with progress and pairs/s."""
        from tqdm import tqdm

        from las2.commands.common import check_number, prepare_output_dir
        from las2.outputs import write_outputs
        from las2.rig.video import FOURCC, StereoFrames, predict_video

        check_number(args.max_frames, "--max-frames", ge=1)
        if self.sbs and args.right is not None:
            raise InputError("with --sbs give one side-by-side video, not LEFT and RIGHT")
        if not self.sbs and args.right is None:
            raise InputError("--video needs LEFT and RIGHT videos (or one side-by-side video with --sbs)")
        frame_kinds = [k.strip().lower() for k in (args.frames or "").split(",") if k.strip()]
        bad = [k for k in frame_kinds if k not in FRAME_KINDS]
        if bad:
            raise InputError(f"unknown --frames kind(s) {', '.join(bad)}; choose from {','.join(FRAME_KINDS)}")
        out_dir = prepare_output_dir(args.output_dir)  # before any model is loaded
        name = Path(args.left).stem
        output = Path(args.video_out) if args.video_out else out_dir / f"{name}_disp.mp4"
        if output.suffix.lower() not in FOURCC:
            raise InputError(f"--video-out must end in one of {', '.join(FOURCC)}, got {output.name}")
        frames = StereoFrames(args.left, args.right, sbs=self.sbs, max_frames=args.max_frames)
        if self.rectifier is not None:
            w, h = frames.size
            self.rectifier.check_size(np.zeros((h, w), np.uint8), f"the {'half ' if self.sbs else ''}video frames")
        matcher = build_matcher(args)
        total = len(frames) or None
        info(
            f"las2 predict: video {frames.size[0]}×{frames.size[1]} @ {frames.fps:.3g} fps"
            f"{f', {total} frame pairs' if total else ''}, model {getattr(matcher, 'model_name', 'onnx')}"
        )

        def save_frame(index: int, disparity: np.ndarray, _prediction: Any) -> None:
            write_outputs(out_dir, f"{name}_{index:06d}", frame_kinds, disparity, None)

        with tqdm(total=total, desc="video", unit="pair") as bar:
            stats = predict_video(
                matcher,
                frames,
                output,
                fps=frames.fps,
                vmin=args.vmin,
                vmax=args.vmax,
                per_frame_range=args.per_frame_range,
                transform=(lambda l, r: self.prepare(l, r, "frame 0")) if self.rectifier is not None else None,
                postprocess=self.rectifier.unrectify_disparity if self.unrectify else None,
                on_frame=save_frame if frame_kinds else None,
                progress=bar.update,
            )
        colours = "per frame" if args.per_frame_range else f"{stats.vmin:.1f}-{stats.vmax:.1f} px"
        info(
            f"las2 predict: {stats.frames} frame pairs in {stats.seconds:.1f} s = {stats.fps:.2f} pairs/s "
            f"(inference alone {stats.inference_fps:.2f} pairs/s); colour range {colours}"
        )
        print(output)
        return 0


def from_args(args: argparse.Namespace) -> RigPipeline | None:
    """A :class:`RigPipeline` when a real-rig option is used (or RIGHT is missing), else None."""
    return RigPipeline(args) if wanted(args) else None
