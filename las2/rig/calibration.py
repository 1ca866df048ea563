"""Stereo calibrations: :class:`StereoCalibration` and the readers of OpenCV, ROS and KITTI calibration files.

Every stereo network assumes a rectified pair: the same focal length, parallel optical axes and horizontal epipolar
lines (a scene point has the same row in both views). A rig from the shelf gives instead two distorted images and a
calibration. This module turns the calibration into rectification maps with OpenCV (``stereoRectify`` +
``initUndistortRectifyMap``) and applies them.

Calibration formats (:func:`read_calibration` detects which):

- **OpenCV** ``stereoCalibrate`` output written by ``cv::FileStorage`` as YAML or JSON: ``K1 D1 K2 D2 R T`` (also
  read as ``M1``/``cameraMatrix1``, ``dist1``/``distCoeffs1``, ...) and the image size (``image_size: [w, h]``,
  ``imageSize`` or ``image_width`` + ``image_height``). ``R`` may be a 3×3 matrix or a Rodrigues 3-vector.
- **ROS** ``camera_info`` for each camera (``camera_calibration`` YAML: ``camera_matrix``,
  ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``; or the message fields
  ``K D R P``): two files, or one file with a ``left`` and a ``right`` entry. The extrinsics are recovered from
  the rectification: R = R_rightᵀ·R_left, T = R_rightᵀ·K'⁻¹·P_right[:, 3].
- **KITTI raw** ``calib_cam_to_cam.txt``: the unrectified ``K_0x D_0x R_0x T_0x S_0x`` of two cameras (02/03 colour
  by default, 00/01 grey), composed into the pair's R = R_b·R_aᵀ, T = T_b − R·T_a.

Conventions (OpenCV's): ``R``, ``T`` take a point from the left camera frame to the right one, X_r = R·X_l + T;
T is stored in metres (``units`` converts files written in mm or cm). The rectified views share one focal length and
principal point (``CALIB_ZERO_DISPARITY``), so disparity d = x_left − x_right ≥ 0 and depth = f·B / d.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError

__all__ = [
    "CalibrationError",
    "StereoCalibration",
    "read_calibration",
    "read_opencv_calibration",
    "read_ros_calibration",
    "read_kitti_calibration",
]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
DISTORTION_SIZES = (0, 4, 5, 8, 12, 14)
_ROTATION_TOL = 1e-3


class CalibrationError(InputError):
    """A calibration file is missing keys, is unreadable, or describes an impossible rig."""


def require_cv2(extra: str = "rig") -> Any:
    """Import OpenCV or raise an :class:`InputError` naming the extra that installs it."""
    try:
        import cv2
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(f"this needs OpenCV: install las2[{extra}] (pip install 'las2[{extra}]')") from None
    return cv2


# ----------------------------------------------------------------------------------------------------------
# Calibration
# ----------------------------------------------------------------------------------------------------------


def rodrigues(vector: Sequence[float]) -> np.ndarray:
    """Rotation vector (axis × angle in radians, 3 values) → 3×3 rotation matrix."""
    r = np.asarray(vector, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx)


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """An unrectified, calibrated stereo pair (OpenCV ``stereoCalibrate`` conventions).

    Attributes:
        K1, K2: float64 3×3 camera matrices of the left and right camera (pixels).
        D1, D2: float64 distortion coefficients in OpenCV order (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4
            [τx τy]]]]); 0, 4, 5, 8, 12 or 14 values.
        R: float64 3×3 rotation from the left camera frame to the right one (X_r = R·X_l + T).
        T: float64 (3,) translation from the left camera frame to the right one, metres.
        image_size: (width, height) of the calibrated images in pixels.
        source: where it was read from (for messages).

    Construction validates everything and raises :class:`CalibrationError` with one clear message.
    """

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]
    source: str = "calibration"

    def __post_init__(self) -> None:
        src = self.source
        fix = object.__setattr__
        for name in ("K1", "K2"):
            k = _as_matrix(getattr(self, name), (3, 3), name, src)
            if not (k[0, 0] > 0 and k[1, 1] > 0) or not np.allclose(k[2], [0.0, 0.0, 1.0], atol=1e-6):
                raise CalibrationError(f"{src}: {name} is not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1]: {_fmt(k)}")
            fix(self, name, k)
        for name in ("D1", "D2"):
            d = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if d.size not in DISTORTION_SIZES or not np.isfinite(d).all():
                raise CalibrationError(
                    f"{src}: {name} has {d.size} distortion coefficients; OpenCV takes "
                    f"{', '.join(map(str, DISTORTION_SIZES[1:]))}"
                )
            fix(self, name, d)
        r = np.asarray(self.R, dtype=np.float64)
        if r.size == 3:
            r = rodrigues(r)
        r = _as_matrix(r, (3, 3), "R", src)
        det = float(np.linalg.det(r))
        if abs(det) < 1e-6:
            raise CalibrationError(f"{src}: R is singular (det = {det:.3g}); it must be a rotation matrix")
        ortho = float(np.abs(r @ r.T - np.eye(3)).max())
        if ortho > _ROTATION_TOL or det < 0:
            raise CalibrationError(
                f"{src}: R is not a rotation matrix (det = {det:.4f}, max |R·Rᵀ − I| = {ortho:.2g}); "
                "expected the left-to-right rotation of stereoCalibrate"
            )
        u, _, vt = np.linalg.svd(r)  # nearest exact rotation (files round to a few digits)
        fix(self, "R", u @ vt)
        t = np.asarray(self.T, dtype=np.float64).reshape(-1)
        if t.size != 3 or not np.isfinite(t).all():
            raise CalibrationError(f"{src}: T must have 3 finite values, got {t.size}")
        if float(np.linalg.norm(t)) < 1e-9:
            raise CalibrationError(f"{src}: T is zero: the two cameras have no baseline")
        fix(self, "T", t)
        try:
            w, h = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise CalibrationError(f"{src}: image size must be (width, height), got {self.image_size!r}") from None
        if w < 1 or h < 1:
            raise CalibrationError(f"{src}: image size must be positive, got {w}×{h}")
        fix(self, "image_size", (w, h))

    @property
    def baseline(self) -> float:
        """Distance between the camera centres, metres (‖T‖)."""
        return float(np.linalg.norm(self.T))

    def key(self) -> bytes:
        """Bytes identifying this calibration (for map caches)."""
        parts = [self.K1, self.D1, self.K2, self.D2, self.R, self.T, np.asarray(self.image_size, np.float64)]
        return b"".join(np.ascontiguousarray(p, dtype=np.float64).tobytes() + b"|" for p in parts)

    def scaled_to(self, width: int, height: int) -> StereoCalibration:
        """The same rig for images resized to ``width``×``height`` (camera matrices scaled; T, R, D unchanged)."""
        sx, sy = width / self.image_size[0], height / self.image_size[1]
        scale = np.diag([sx, sy, 1.0])
        return StereoCalibration(
            scale @ self.K1, self.D1, scale @ self.K2, self.D2, self.R, self.T, (width, height), self.source
        )

    def to_opencv_yaml(self) -> str:
        """This calibration as OpenCV FileStorage YAML (``K1 D1 K2 D2 R T image_size``; T in metres)."""
        lines = ["%YAML:1.0", "---", f"image_size: [ {self.image_size[0]}, {self.image_size[1]} ]"]
        for name in ("K1", "D1", "K2", "D2", "R", "T"):
            lines.append(_opencv_matrix_yaml(name, getattr(self, name)))
        return "\n".join(lines) + "\n"


def _fmt(a: np.ndarray) -> str:
    return np.array2string(np.asarray(a), precision=4, separator=" ", max_line_width=200).replace("\n", "")


def _as_matrix(value: Any, shape: tuple[int, int], name: str, src: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.size != shape[0] * shape[1]:
        raise CalibrationError(f"{src}: {name} must be {shape[0]}×{shape[1]}, got {a.size} values")
    a = a.reshape(shape)
    if not np.isfinite(a).all():
        raise CalibrationError(f"{src}: {name} has non-finite values")
    return a


def _opencv_matrix_yaml(name: str, value: np.ndarray) -> str:
    a = np.asarray(value, dtype=np.float64)
    rows, cols = a.shape if a.ndim == 2 else ((1, a.size) if name.startswith("D") else (a.size, 1))
    data = ", ".join(repr(float(v)) for v in a.reshape(-1))
    return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]"


_OPENCV_KEYS = {
    "K1": ("K1", "M1", "cameraMatrix1", "camera_matrix_1", "camera_matrix1", "left_camera_matrix"),
    "D1": ("D1", "dist1", "distCoeffs1", "dist_coeffs1", "dist_coeffs_1", "left_dist_coeffs"),
    "K2": ("K2", "M2", "cameraMatrix2", "camera_matrix_2", "camera_matrix2", "right_camera_matrix"),
    "D2": ("D2", "dist2", "distCoeffs2", "dist_coeffs2", "dist_coeffs_2", "right_dist_coeffs"),
    "R": ("R", "rotation", "R_lr"),
    "T": ("T", "translation", "T_lr"),
}
_SIZE_KEYS = ("image_size", "imageSize", "img_size", "size")
_WH_KEYS = (("image_width", "image_height"), ("imageWidth", "imageHeight"), ("width", "height"))


def _load_mapping(path: Path) -> Any:
    """Parse a YAML (OpenCV FileStorage dialect allowed) or JSON file into Python objects."""
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"cannot read calibration {path}: {exc}") from exc
    try:
        if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
            return json.loads(text)
        if path.suffix.lower() == ".xml" or text.lstrip().startswith("<?xml"):
            raise CalibrationError(f"{path}: XML FileStorage is not read; write the calibration as YAML or JSON")
        text = re.sub(r"^%YAML[: ]?\d\.\d.*$", "", text, flags=re.M)  # OpenCV writes the non-standard '%YAML:1.0'
        text = re.sub(r"!!opencv-(?:nd-)?matrix", "", text)
        return yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"cannot parse calibration {path}: {first}") from exc


def _matrix_node(node: Any, name: str, src: str) -> np.ndarray:
    """An OpenCV matrix node ({rows, cols, data}), a (nested) list, or a number list → float64 array."""
    if isinstance(node, Mapping):
        if "data" not in node:
            raise CalibrationError(f"{src}: {name} has no 'data' entry")
        data = np.asarray(node["data"], dtype=np.float64).reshape(-1)
        rows, cols = node.get("rows"), node.get("cols")
        if rows is not None and cols is not None:
            if int(rows) * int(cols) != data.size:
                raise CalibrationError(f"{src}: {name} says {rows}×{cols} but has {data.size} values")
            return data.reshape(int(rows), int(cols))
        return data
    try:
        return np.asarray(node, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{src}: {name} is not a matrix: {node!r}") from None


def _lookup(data: Mapping, names: Sequence[str]) -> Any:
    for n in names:
        if n in data:
            return data[n]
    return None


def _image_size(data: Mapping, src: str) -> tuple[int, int]:
    size = _lookup(data, _SIZE_KEYS)
    if size is not None:
        values = np.asarray(_matrix_node(size, "image_size", src)).reshape(-1)
        if values.size != 2:
            raise CalibrationError(f"{src}: image_size must be [width, height], got {values.size} values")
        return int(values[0]), int(values[1])
    for wk, hk in _WH_KEYS:
        if wk in data and hk in data:
            return int(data[wk]), int(data[hk])
    raise CalibrationError(
        f"{src}: missing the image size (image_size: [width, height], or image_width and image_height)"
    )


def calibration_from_mapping(data: Mapping, source: str, units: str = "m") -> StereoCalibration:
    """A :class:`StereoCalibration` from a parsed OpenCV-style mapping (``K1 D1 K2 D2 R T`` + image size)."""
    if not isinstance(data, Mapping):
        raise CalibrationError(f"{source}: expected a mapping of named matrices (K1, D1, K2, D2, R, T)")
    values = {}
    for key, names in _OPENCV_KEYS.items():
        node = _lookup(data, names)
        if node is None:
            also = f" (also read as {', '.join(names[1:])})" if len(names) > 1 else ""
            raise CalibrationError(f"{source}: missing {key}{also}")
        values[key] = _matrix_node(node, key, source)
    scale = _unit_scale(units)
    return StereoCalibration(
        values["K1"],
        values["D1"],
        values["K2"],
        values["D2"],
        values["R"],
        values["T"].reshape(-1) * scale,
        _image_size(data, source),
        source,
    )


def _unit_scale(units: str) -> float:
    if units not in UNITS:
        raise InputError(f"unknown calibration units {units!r}; choose from {', '.join(UNITS)}")
    return UNITS[units]


def read_opencv_calibration(path: str | Path, units: str = "m") -> StereoCalibration:
    """Read an OpenCV FileStorage YAML/JSON stereo calibration (``K1 D1 K2 D2 R T`` + image size).

    ``units`` is the length unit of ``T`` in the file (``m``, ``cm`` or ``mm``: the unit of the calibration
    target's square size); the result is in metres.
    """
    path = _existing(path)
    return calibration_from_mapping(_load_mapping(path), str(path), units)


# --- ROS camera_info ---------------------------------------------------------------------------------------


def _is_camera_info(node: Any) -> bool:
    return isinstance(node, Mapping) and any(k in node for k in ("camera_matrix", "K", "k"))


def _ros_field(info: Mapping, names: Sequence[str], shape: tuple[int, int] | None, what: str, src: str) -> np.ndarray:
    node = _lookup(info, names)
    if node is None:
        raise CalibrationError(f"{src}: missing {names[0]} ({what})")
    a = _matrix_node(node, names[0], src)
    return _as_matrix(a, shape, names[0], src) if shape else a.reshape(-1)


def _ros_camera(info: Mapping, src: str) -> dict[str, Any]:
    model = str(info.get("distortion_model", "plumb_bob")).lower()
    if model in ("equidistant", "fisheye", "kannala_brandt"):
        raise CalibrationError(f"{src}: distortion model {model!r} (fisheye) is not supported; use plumb_bob")
    width = _lookup(info, ("image_width", "width"))
    height = _lookup(info, ("image_height", "height"))
    if width is None or height is None:
        raise CalibrationError(f"{src}: missing image_width/image_height")
    return {
        "K": _ros_field(info, ("camera_matrix", "K", "k"), (3, 3), "camera matrix", src),
        "D": _ros_field(info, ("distortion_coefficients", "D", "d"), None, "distortion", src),
        "R": _ros_field(info, ("rectification_matrix", "R", "r"), (3, 3), "rectification rotation", src),
        "P": _ros_field(info, ("projection_matrix", "P", "p"), (3, 4), "rectified projection", src),
        "size": (int(width), int(height)),
    }


def _ros_pair_from_file(data: Any, src: str) -> tuple[Mapping, Mapping]:
    if not isinstance(data, Mapping):
        raise CalibrationError(f"{src}: not a ROS camera_info mapping")
    if _is_camera_info(data):
        raise CalibrationError(
            f"{src}: ROS camera_info of one camera; give the right camera's file too (--calib LEFT.yaml --calib "
            "RIGHT.yaml), or one file with 'left' and 'right' entries"
        )
    infos = {str(k).lower(): v for k, v in data.items() if _is_camera_info(v)}
    left = next((v for k, v in infos.items() if "left" in k), None)
    right = next((v for k, v in infos.items() if "right" in k), None)
    if left is None or right is None:
        if len(infos) != 2:
            raise CalibrationError(f"{src}: expected 'left' and 'right' camera_info entries, found {len(infos)}")
        left, right = infos.values()
    return left, right


def read_ros_calibration(left: str | Path, right: str | Path | None = None, units: str = "m") -> StereoCalibration:
    """Read a ROS ``camera_info`` pair: two YAML files, or one with ``left`` and ``right`` entries.

    ROS stores each camera's rectification (R) and rectified projection (P, with P_right[0, 3] = −f'·B); the
    stereo extrinsics follow as R = R_rightᵀ·R_left and T = R_rightᵀ·(K'_right⁻¹·P_right[:, 3] −
    K'_left⁻¹·P_left[:, 3]).
    """
    left_path = _existing(left)
    if right is None:
        src = str(left_path)
        left_info, right_info = _ros_pair_from_file(_load_mapping(left_path), src)
    else:
        right_path = _existing(right)
        src = f"{left_path} + {right_path}"
        left_info, right_info = _load_mapping(left_path), _load_mapping(right_path)
        for info, p in ((left_info, left_path), (right_info, right_path)):
            if not _is_camera_info(info):
                raise CalibrationError(f"{p}: not a ROS camera_info file (no camera_matrix / K)")
    cam_l, cam_r = _ros_camera(left_info, src + " (left)"), _ros_camera(right_info, src + " (right)")
    if cam_l["size"] != cam_r["size"]:
        raise CalibrationError(
            f"{src}: the two cameras have different image sizes {cam_l['size']} and {cam_r['size']} (width, height)"
        )
    t_l = np.linalg.solve(cam_l["P"][:, :3], cam_l["P"][:, 3])
    t_r = np.linalg.solve(cam_r["P"][:, :3], cam_r["P"][:, 3])
    t_rect = t_r - t_l
    if float(np.linalg.norm(t_rect)) < 1e-9:
        raise CalibrationError(
            f"{src}: the right camera's projection_matrix has no baseline (P[0, 3] = 0): a monocular calibration, "
            "or the same file twice?"
        )
    for name, cam in (("left", cam_l), ("right", cam_r)):
        if abs(abs(float(np.linalg.det(cam["R"]))) - 1.0) > 1e-2:
            raise CalibrationError(f"{src}: the {name} rectification_matrix is not a rotation")
    rot = cam_r["R"].T @ cam_l["R"]
    trans = cam_r["R"].T @ t_rect * _unit_scale(units)
    return StereoCalibration(cam_l["K"], cam_l["D"], cam_r["K"], cam_r["D"], rot, trans, cam_l["size"], src)


# --- KITTI raw ---------------------------------------------------------------------------------------------


def read_kitti_calibration(path: str | Path, cameras: tuple[int, int] = (2, 3)) -> StereoCalibration:
    """Read the unrectified pair ``cameras`` (default 02/03, the colour cameras; 00/01 grey) of a KITTI raw
    ``calib_cam_to_cam.txt``.

    KITTI gives each camera's pose relative to camera 00 (X_x = R_0x·X_0 + T_0x, metres), so the pair's
    extrinsics are R = R_b·R_aᵀ and T = T_b − R·T_a.
    """
    from las2.data.formats import read_kitti_calib
    from las2.errors import Las2Error

    path = _existing(path)
    try:
        data = read_kitti_calib(path)
    except Las2Error as exc:
        raise CalibrationError(str(exc)) from exc
    a, b = (int(c) for c in cameras)
    values = {}
    for cam in (a, b):
        for key, shape in (("K", (3, 3)), ("D", None), ("R", (3, 3)), ("T", None), ("S", None)):
            name = f"{key}_{cam:02d}"
            if name not in data or isinstance(data[name], str):
                raise CalibrationError(f"{path}: missing {name} (a KITTI raw calib_cam_to_cam.txt has K/D/R/T/S_0x)")
            values[name] = _as_matrix(data[name], shape, name, str(path)) if shape else np.asarray(data[name])
    size_a, size_b = values[f"S_{a:02d}"].reshape(-1), values[f"S_{b:02d}"].reshape(-1)
    if size_a.size != 2 or not np.allclose(size_a, size_b):
        raise CalibrationError(f"{path}: S_{a:02d} and S_{b:02d} must both be the same 'width height'")
    r_a, r_b = values[f"R_{a:02d}"], values[f"R_{b:02d}"]
    t_a, t_b = values[f"T_{a:02d}"].reshape(3), values[f"T_{b:02d}"].reshape(3)
    rot = r_b @ r_a.T
    return StereoCalibration(
        values[f"K_{a:02d}"],
        values[f"D_{a:02d}"],
        values[f"K_{b:02d}"],
        values[f"D_{b:02d}"],
        rot,
        t_b - rot @ t_a,
        (int(round(size_a[0])), int(round(size_a[1]))),
        f"{path} (cameras {a:02d}/{b:02d})",
    )


# --- dispatch ----------------------------------------------------------------------------------------------


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"calibration file not found: {p}")
    return p


def read_calibration(
    path: str | Path,
    right: str | Path | None = None,
    *,
    units: str = "m",
    kitti_cameras: tuple[int, int] = (2, 3),
) -> StereoCalibration:
    """Read a stereo calibration in any supported format (see the module docstring).

    Args:
        path: OpenCV YAML/JSON, ROS camera_info YAML (left camera, or both), or KITTI raw calib_cam_to_cam.txt.
        right: the right camera's ROS camera_info file, when the cameras are in two files.
        units: length unit of T in OpenCV/ROS files (``m``, ``cm``, ``mm``); KITTI is always metres.
        kitti_cameras: which two KITTI cameras form the pair.
    Raises:
        CalibrationError: one line naming the file and what is wrong.
    """
    p = _existing(path)
    if right is not None:
        return read_ros_calibration(p, right, units)
    head = p.read_bytes()[:65536].decode("utf-8", errors="replace")
    if re.search(r"^\s*K_0\d\s*:", head, flags=re.M):
        return read_kitti_calibration(p, kitti_cameras)
    if re.search(r"^\s*cam0\s*=", head, flags=re.M):
        raise CalibrationError(
            f"{p} is a Middlebury/ETH3D calib.txt of an already rectified pair: no rectification needed, pass it "
            "to `las2 predict --calib` for the point cloud"
        )
    data = _load_mapping(p)
    if isinstance(data, Mapping) and _lookup(data, _OPENCV_KEYS["K1"]) is None:
        if _is_camera_info(data) or any(_is_camera_info(v) for v in data.values()):
            return read_ros_calibration(p, None, units)
    return calibration_from_mapping(data, str(p), units)
