"""One request of ``las2 serve``: uploaded files → checked pair → prediction → output files.

No web framework here: the uploads arrive as files in a request folder (:class:`Uploads`), and every step is the
one ``las2 predict`` takes for the same files and options: its option checks
(:func:`las2.commands.predict_options.check_predict_args`), its readers (:func:`las2.inference.image_input.to_rgb`,
or :class:`las2.commands.rig.RigPipeline` for side-by-side frames and calibrations to rectify), its intrinsics
(:func:`las2.commands.predict.intrinsics_from_args`) and its writers (:func:`las2.outputs.write_outputs`), so a
``png16`` answer has the bytes of ``las2 predict --save png16``, and a bad input gets the message the CLI prints.
"""

from __future__ import annotations

import argparse
import math
import re
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError

FORMATS = ("png16", "pfm", "npy", "color", "conf", "ply", "json")
"""What ``POST /api/disparity?format=…`` returns: one of ``las2 predict``'s files, or a JSON summary."""

FILE_NAMES = {
    "png16": "{stem}_disp.png",
    "pfm": "{stem}_disp.pfm",
    "npy": "{stem}_disp.npy",
    "color": "{stem}_color.png",
    "conf": "{stem}_conf.png",
    "ply": "{stem}.ply",
}
"""The file name ``las2 predict`` gives each output kind, by the left image's stem."""

MEDIA_TYPES = {"png16": "image/png", "color": "image/png", "conf": "image/png"}
"""Content types of the image outputs; the others are ``application/octet-stream``."""

FIELDS = ("left", "right", "sbs", "calib", "rectify")
"""The multipart fields a request may upload files in (``rectify`` up to twice: ROS left then right)."""


class TooLarge(InputError):
    """An upload over the server's bounds (bytes of the request, pixels of a view): HTTP 413."""


@dataclass
class Uploads:
    """The files of one request, saved in its folder as ``<folder>/<field>/<file name>``.

    Attributes:
        folder: the request's temporary folder (removed after the answer).
        files: field name → saved paths (``rectify`` may hold two).
    """

    folder: Path
    files: dict[str, list[Path]] = field(default_factory=dict)

    def save(self, name: str, filename: str | None, data: Any) -> Path:
        """Save one upload (``data``: a binary file object) under field ``name``; the file keeps the base name
        of ``filename`` (for messages and output names), or the field's name when it has none."""
        import shutil

        base = re.sub(r"[^\w.\-]+", "_", Path(filename or "").name).strip("._") or name
        folder = self.folder / name / str(len(self.files.get(name, [])))
        folder.mkdir(parents=True)
        path = folder / base
        with open(path, "wb") as out:
            shutil.copyfileobj(data, out)
        self.files.setdefault(name, []).append(path)
        return path

    def one(self, name: str) -> Path | None:
        """The single file of field ``name``, None when absent; :class:`InputError` when given twice."""
        paths = self.files.get(name, [])
        if len(paths) > 1:
            raise InputError(f"give one file in the field {name}, got {len(paths)}")
        return paths[0] if paths else None

    def clean(self, message: str) -> str:
        """``message`` with the request folder taken out of the paths it names (``…/left/0/im0.png`` → ``im0.png``)."""
        return re.sub(re.escape(str(self.folder)) + r"/\w+/\d+/", "", message)


@dataclass(frozen=True)
class Options:
    """The query options of ``POST /api/disparity``, with ``las2 predict``'s meaning and units.

    ``max_disp`` / ``scale``: downscaled run (px at input resolution / factor in [1/16, 1]); ``fx``, ``fy``, ``cx``,
    ``cy``, ``doffs`` in pixels and ``baseline`` in metres: the rectified camera for the point cloud;
    ``max_depth`` (metres): points farther are dropped; ``vmin`` / ``vmax`` (px): the colour range;
    ``alpha``, ``calib_units``: how an uploaded ``rectify`` calibration is applied (as ``--alpha``,
    ``--calib-units``).
    """

    max_disp: float | None = None
    scale: float | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    baseline: float | None = None
    doffs: float = 0.0
    max_depth: float | None = None
    vmin: float | None = None
    vmax: float | None = None
    alpha: float = 0.0
    calib_units: str = "m"


@dataclass
class PairResult:
    """A predicted pair and what its outputs need.

    Attributes:
        stem: output file stem (the left or side-by-side upload's stem).
        disparity: float32 H×W, px of the input resolution.
        confidence: float32 H×W in [0, 1], or None when not computed.
        left: the left view the model saw, uint8 or float32 H×W×3 RGB in 0..255 (rectified when asked).
        intrinsics: :class:`las2.rig.camera.StereoIntrinsics` of the rectified left camera, or None.
        options: the request's options.
        timings: seconds of ``read`` (decode, split, rectify), ``model`` and ``total`` (so far).
        missing_intrinsics: the message a PLY request gets when ``intrinsics`` is None.
    """

    stem: str
    disparity: np.ndarray
    confidence: np.ndarray | None
    left: np.ndarray
    intrinsics: Any
    options: Options
    timings: dict[str, float]
    missing_intrinsics: str = ""

    def finite_range(self) -> tuple[float, float]:
        """(min, max) of the finite disparities (px); (0, 0) when there is none."""
        finite = self.disparity[np.isfinite(self.disparity)]
        return (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)

    def color_range(self) -> tuple[float, float]:
        """The disparities (px) drawn as the coldest and hottest colour: ``vmin``/``vmax`` or the finite range
        (what :func:`las2.outputs.colorize` uses)."""
        lo, hi = self.finite_range()
        o = self.options
        return (lo if o.vmin is None else o.vmin, hi if o.vmax is None else o.vmax)


def predict_namespace(uploads: Uploads, options: Options) -> argparse.Namespace:
    """The ``las2 predict`` arguments that mean the same as this request (model options left to the server)."""

    def path(name: str) -> str | None:
        p = uploads.one(name)
        return None if p is None else str(p)

    rectify = [str(p) for p in uploads.files.get("rectify", [])] or None
    sbs = path("sbs")
    return argparse.Namespace(
        left=sbs or path("left"),
        right=None if sbs else path("right"),
        sbs=sbs is not None,
        rectify=rectify,
        unrectify=False,
        video=False,
        frames=None,
        video_out=None,
        max_frames=None,
        alpha=options.alpha,
        calib_units=options.calib_units,
        kitti_cameras="2,3",
        calib=path("calib"),
        model=None,
        weights=None,
        threads=None,
        iters=None,
        **{name: getattr(options, name) for name in ("scale", "max_disp", "vmin", "vmax", "max_depth")},
        **{name: getattr(options, name) for name in ("fx", "fy", "cx", "cy", "baseline", "doffs")},
    )


def check_request(uploads: Uploads) -> None:
    """The fields a request must hold: ``left`` and ``right``, or ``sbs`` alone (one :class:`InputError`)."""
    unknown = sorted(set(uploads.files) - set(FIELDS))
    if unknown:
        raise InputError(f"unknown upload field(s) {', '.join(unknown)}; the fields are {', '.join(FIELDS)}")
    has = {name: uploads.one(name) is not None for name in ("left", "right", "sbs")}
    if has["sbs"] and (has["left"] or has["right"]):
        raise InputError("give left and right images, or one side-by-side image sbs, not both")
    if not has["sbs"] and not (has["left"] and has["right"]):
        missing = [name for name in ("left", "right") if not has[name]]
        raise InputError(
            f"missing field(s) {' and '.join(missing)}: give left and right images, or one side-by-side image sbs"
        )
    if len(uploads.files.get("rectify", [])) > 2:
        raise InputError(
            f"at most two rectify calibration files (ROS left + right), got {len(uploads.files['rectify'])}"
        )


def check_pixels(path: Path, max_pixels: int, side_by_side: bool = False) -> None:
    """Refuse (:class:`TooLarge`) an image whose header says it is larger than ``max_pixels`` per view, before it
    is decoded; files PIL cannot open are left to the reader, which names what is wrong with them."""
    from PIL import Image

    try:
        with Image.open(path) as image:
            width, height = image.size
    except Exception:  # not an image, or one PIL refuses to open: the reader says so
        return
    pixels = width * height / (2 if side_by_side else 1)
    if pixels > max_pixels:
        raise TooLarge(
            f"{path.name} is {width}×{height} px ({pixels / 1e6:.1f} MP a view); this server takes at most "
            f"{max_pixels / 1e6:g} MP a view (las2 serve --max-megapixels)"
        )


def read_pair(args: argparse.Namespace, max_pixels: int) -> tuple[np.ndarray, np.ndarray, Any]:
    """The pair ``las2 predict`` would match for ``args``, and the rectified left camera (or None).

    Returns (left, right, intrinsics): RGB H×W×3 views in 0..255 (uint8 for a plain pair, float32 when split or
    rectified, as in ``las2 predict``) and a :class:`las2.rig.camera.StereoIntrinsics` from ``calib``, the camera
    options or the rectification, None without any.
    """
    from las2.commands import rig as rig_options
    from las2.commands.predict import intrinsics_from_args
    from las2.commands.predict_options import check_predict_args
    from las2.inference.image_input import check_pair, to_rgb

    check_predict_args(args)
    for image in (args.left, args.right):
        if image is not None:
            check_pixels(Path(image), max_pixels, side_by_side=args.sbs)
    rig = rig_options.from_args(args)
    rectified = rig is not None and rig.rectifier is not None  # the rectification brings its own camera
    given = None  # the camera given as a file or as numbers
    if not rectified and (args.calib or any(getattr(args, n) is not None for n in ("fx", "cx", "cy", "baseline"))):
        given = intrinsics_from_args(args)
    if rig is not None:
        left, right = rig.load(Path(args.left), None if args.right is None else Path(args.right), Path(args.left).stem)
    else:
        left, right = to_rgb(args.left, keep_uint8=True), to_rgb(args.right, keep_uint8=True)
        check_pair(left, right)
    if given is not None:
        given.check_image_size(*left.shape[:2], source=Path(args.calib).name if args.calib else "the camera options")
    return left, right, rig.intrinsics if rectified else given


def predict_pair(
    matcher: Any, uploads: Uploads, options: Options, fmt: str, max_pixels: int, model_lock: threading.Lock
) -> PairResult:
    """Check, read and predict one request's pair (:class:`InputError` with the CLI's message when it is bad).

    The confidence is computed only for the formats that show it (``json``, ``conf``), as ``las2 predict``
    computes it only when it writes it. ``model_lock`` serialises the model calls of the server.
    """
    from las2.commands.predict import intrinsics_from_args

    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; choose from {'|'.join(FORMATS)}")
    check_request(uploads)
    start = time.perf_counter()
    args = predict_namespace(uploads, options)
    left, right, intrinsics = read_pair(args, max_pixels)
    missing = ""
    if intrinsics is None:
        try:
            intrinsics_from_args(args)  # raises the CLI's message for a point cloud without a camera
        except InputError as exc:
            missing = str(exc)
        if fmt == "ply":
            raise InputError(missing)
    read_done = time.perf_counter()
    with model_lock:
        prediction = matcher.predict(
            left, right, scale=args.scale, max_disp=args.max_disp, confidence=fmt in ("json", "conf")
        )
    model_done = time.perf_counter()
    return PairResult(
        stem=Path(args.left).stem,
        disparity=prediction.disparity,
        confidence=prediction.confidence,
        left=left,
        intrinsics=intrinsics,
        options=options,
        timings={"read": read_done - start, "model": model_done - read_done, "total": model_done - start},
        missing_intrinsics=missing,
    )


def encode(result: PairResult, kind: str) -> bytes:
    """The bytes of one ``las2 predict`` output file for ``result`` (written by :func:`las2.outputs.write_outputs`
    into a temporary folder and read back, so they are the CLI's bytes)."""
    from las2.outputs import write_outputs

    if kind not in FILE_NAMES:
        raise InputError(f"unknown output {kind!r}; choose from {'|'.join(FILE_NAMES)}")
    if kind == "ply" and result.intrinsics is None:
        raise InputError(result.missing_intrinsics)
    if kind == "conf" and result.confidence is None:
        raise InputError("this model gives no confidence")
    o = result.options
    with tempfile.TemporaryDirectory(prefix="las2-serve-") as folder:
        (path,) = write_outputs(
            Path(folder),
            "pair",
            [kind],
            result.disparity,
            result.confidence,
            result.left,
            result.intrinsics,
            o.vmin,
            o.vmax,
            o.max_depth,
        )
        return path.read_bytes()


def view_points(result: PairResult, max_points: int) -> tuple[bytes, bool]:
    """The point cloud of the page's 3-D view: at most ``max_points`` points on a regular grid of the map.

    Without intrinsics the camera is assumed (focal length = image width, principal point in the centre, baseline
    1): the shape of the scene, not its size. The farthest 2 % of points (or those past ``max_depth``) are left
    out so that a few points at near-zero disparity do not flatten the view.

    Returns (data, metric): ``data`` is ``b"L2PC"``, the point count N as uint32, N×3 float32 x, y, z (left
    camera frame: x right, y down, z forward; metres when ``metric``), N×3 uint8 RGB, all little-endian.
    """
    from las2.rig.camera import StereoIntrinsics, disparity_to_points

    h, w = result.disparity.shape
    step = max(1, math.ceil(math.sqrt(h * w / max(1, max_points))))
    intrinsics = result.intrinsics
    if intrinsics is None:
        intrinsics = StereoIntrinsics(float(w), float(w), (w - 1) / 2.0, (h - 1) / 2.0, 1.0)
    # a grid of every step-th pixel is the same scene seen by a camera with intrinsics scaled by 1/step
    points, index = disparity_to_points(
        result.disparity[::step, ::step] / step, intrinsics.scaled(1.0 / step), result.options.max_depth
    )
    colors = np.clip(np.asarray(result.left[::step, ::step]), 0, 255).astype(np.uint8).reshape(-1, 3)[index]
    if len(points) > 50:
        keep = points[:, 2] <= np.quantile(points[:, 2], 0.98)
        points, colors = points[keep], colors[keep]
    header = b"L2PC" + np.uint32(len(points)).astype("<u4").tobytes()
    data = header + np.ascontiguousarray(points, dtype="<f4").tobytes() + np.ascontiguousarray(colors).tobytes()
    return data, result.intrinsics is not None


class ResultStore:
    """The last few results, by a random id, for the page's images, downloads and 3-D view (thread-safe)."""

    def __init__(self, slots: int) -> None:
        self.slots = max(1, int(slots))
        self._items: OrderedDict[str, PairResult] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, result: PairResult) -> str:
        import secrets

        key = secrets.token_urlsafe(12)
        with self._lock:
            self._items[key] = result
            while len(self._items) > self.slots:
                self._items.popitem(last=False)
        return key

    def get(self, key: str) -> PairResult | None:
        with self._lock:
            return self._items.get(key)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


def summary(result: PairResult, matcher: Any, key: str | None) -> dict[str, Any]:
    """The ``format=json`` answer: shape, disparity range, timings, model; with ``key``, the result's URLs."""
    lo, hi = result.finite_range()
    c_lo, c_hi = result.color_range()
    k = result.intrinsics
    answer: dict[str, Any] = {
        "shape": list(result.disparity.shape),
        "range": {"min": lo, "max": hi, "unit": "px"},
        "color_range": {"min": c_lo, "max": c_hi},
        "timings": {f"{name}_s": round(value, 4) for name, value in result.timings.items()},
        "model": describe_matcher(matcher),
        "intrinsics": None
        if k is None
        else {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "baseline_m": k.baseline, "doffs": k.doffs},
        "ply": k is not None,
        "ply_message": result.missing_intrinsics,
    }
    if key is not None:
        answer["id"] = key
        answer["files"] = {
            kind: f"/api/result/{key}/{kind}"
            for kind in FILE_NAMES
            if (kind != "ply" or k is not None) and (kind != "conf" or result.confidence is not None)
        }
        answer["points"] = f"/api/result/{key}/points"
        answer["names"] = {kind: FILE_NAMES[kind].format(stem=result.stem) for kind in FILE_NAMES}
    return answer


def describe_matcher(matcher: Any) -> dict[str, Any]:
    """Model name, weights, device and precision of the server's matcher, and the las2 version."""
    from las2 import __version__

    return {
        "name": getattr(matcher, "model_name", type(matcher).__name__),
        "weights": getattr(matcher, "weights_description", "-"),
        "device": str(getattr(matcher, "device", "cpu")),
        "precision": getattr(matcher, "precision", "fp32"),
        "optimized": bool(getattr(matcher, "optimized", False)),
        "version": __version__,
    }
