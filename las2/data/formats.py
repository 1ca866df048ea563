"""Readers and writers for the image, disparity, depth and calibration files of the stereo datasets.

Every reader raises :class:`las2.errors.DatasetError` naming the file when it is missing, truncated or not in
the expected format. Disparity readers return ``(disparity, valid)``: ``disparity`` is float32 H×W in pixels of
the left view with 0 where there is no ground truth, ``valid`` is bool H×W.

Encodings (see ``shared/docs/datasets.md`` for sources), all selectable by name through
:func:`read_disparity` / :func:`write_disparity`:

===================== =====================================================================================
``pfm``               float32 PFM, non-finite = invalid (SceneFlow, ETH3D, Middlebury)
``npy``               float32 ``.npy`` disparity in px, non-finite or <= 0 = invalid (user data)
``kitti``             uint16 PNG, d = v / 256, v = 0 invalid (KITTI 2012/2015, DrivingStereo half-res)
``drivingstereo-full`` uint16 PNG, d = v / 128, v = 0 invalid (DrivingStereo full-res / weather)
``instereo2k``        uint16 PNG, d = v / 100, v = 0 invalid
``crestereo``         uint16 PNG, d = v / 32, v = 0 invalid
``fsd``               RGB8 PNG, d = (R·255² + G·255 + B) / 1000 (FoundationStereo FSD), 0 = invalid
``fallingthings``     uint16 PNG depth in 0.1 mm, d = fx·B / (v·1e-4 m); needs ``fx``; ``baseline`` 0.06 m
``vkitti2``           uint16 PNG depth in cm, d = fx·B / (v / 100); v = 0 or 65535 (sky) invalid
``tartanair``         float ``.npy`` depth in metres, d = fx·B / depth
``dynamic-replica``   uint16 PNG holding float16 depth bits, d = fx·B / depth; depth < 1e-5 invalid;
                      needs ``fx_baseline`` (focal px × baseline, same unit as depth)
``uasol``             uint16 PNG depth in mm, d = fx·B / (v / 1000), v = 0 invalid; needs ``fx``, ``baseline`` (m)
===================== =====================================================================================
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import DatasetError
from las2.image_input import IMAGE_SUFFIXES  # noqa: F401  (re-exported for the dataset readers)
from las2.image_input import read_image as _read_image_file

PathLike = str | os.PathLike

__all__ = [
    "DISPARITY_ENCODINGS",
    "read_image",
    "write_image",
    "read_pfm",
    "write_pfm",
    "read_png_uint16",
    "write_png_uint16",
    "read_calib",
    "write_calib",
    "read_kitti_calib",
    "read_disparity",
    "write_disparity",
    "read_mask_png",
    "read_npy",
    "read_json",
    "depth_to_disparity",
    "disparity_to_depth",
]


# ----------------------------------------------------------------------------------------------------------
# Images
# ----------------------------------------------------------------------------------------------------------


def _open_pil(path: PathLike):
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    try:
        img = Image.open(p)
        img.load()  # decode now so that truncation is reported here, with the file name
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as exc:
        raise DatasetError(f"cannot read image {p}: {exc} (corrupt or truncated file?)") from exc
    return img


def read_image(path: PathLike) -> np.ndarray:
    """Read an 8- or 16-bit PNG/JPG/WebP/PPM image as uint8 RGB H×W×3: :func:`las2.image_input.read_image`
    (16-bit images: round(v / 257)), raising :class:`DatasetError`."""
    return _read_image_file(path, error=DatasetError)


def write_image(path: PathLike, image: np.ndarray, quality: int = 95) -> None:
    """Write an image. uint8 H×W×3 / H×W → 8-bit PNG or JPEG (by extension); uint16 H×W → 16-bit PNG."""
    from PIL import Image

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    arr = np.asarray(image)
    if arr.dtype == np.uint16:
        if arr.ndim != 2:
            raise ValueError("16-bit images can only be written as single-channel PNG")
        write_png_uint16(p, arr)
        return
    if arr.dtype != np.uint8:
        raise ValueError(f"write_image expects uint8 or uint16, got {arr.dtype}")
    kwargs: dict[str, Any] = {}
    if p.suffix.lower() in (".jpg", ".jpeg"):
        kwargs["quality"] = quality
    Image.fromarray(arr).save(p, **kwargs)


# ----------------------------------------------------------------------------------------------------------
# PFM
# ----------------------------------------------------------------------------------------------------------

_PFM_HEADER = re.compile(rb"^(PF|Pf)\s+(\d+)\s+(\d+)\s+([-+]?[0-9.]+(?:[eE][-+]?\d+)?)\s")


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM file.

    The sign of the scale gives the byte order (negative = little-endian); its magnitude is ignored. Rows are
    stored bottom-to-top and are flipped here.

    Returns:
        float32 array H×W (``Pf``) or H×W×3 (``PF``), top row first, values as stored (inf/NaN kept).
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    data = p.read_bytes()
    m = _PFM_HEADER.match(data[:256])
    if m is None:
        raise DatasetError(f"not a PFM file (bad header): {p}")
    channels = 3 if m.group(1) == b"PF" else 1
    width, height = int(m.group(2)), int(m.group(3))
    scale = float(m.group(4))
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    count = width * height * channels
    offset = m.end()
    if len(data) - offset < count * 4:
        raise DatasetError(
            f"truncated PFM file {p}: header says {width}x{height}x{channels} "
            f"({count * 4} bytes) but only {len(data) - offset} bytes follow"
        )
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.ascontiguousarray(arr.reshape(shape)[::-1], dtype=np.float32)


def write_pfm(path: PathLike, array: np.ndarray, little_endian: bool = True) -> None:
    """Write a float32 H×W or H×W×3 array as PFM (scale ±1, bottom row first)."""
    arr = np.asarray(array, dtype=np.float32)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 2:
        tag = "Pf"
    elif arr.ndim == 3 and arr.shape[2] == 3:
        tag = "PF"
    else:
        raise ValueError(f"PFM holds H×W or H×W×3 arrays, got shape {arr.shape}")
    h, w = arr.shape[:2]
    dtype = "<f4" if little_endian else ">f4"
    scale = -1.0 if little_endian else 1.0
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as f:
        f.write(f"{tag}\n{w} {h}\n{scale}\n".encode("ascii"))
        f.write(np.ascontiguousarray(arr[::-1]).astype(dtype).tobytes())


# ----------------------------------------------------------------------------------------------------------
# 16-bit PNG and masks
# ----------------------------------------------------------------------------------------------------------


def read_png_uint16(path: PathLike) -> np.ndarray:
    """Read a single-channel 16-bit PNG without any conversion to 8 bit. Returns uint16 H×W."""
    img = _open_pil(path)
    if img.mode not in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
        raise DatasetError(f"expected a single-channel 16-bit PNG, got mode {img.mode!r}: {path}")
    arr = np.asarray(img)
    if arr.dtype != np.uint16:
        if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
            raise DatasetError(f"16-bit PNG holds values outside 0..65535: {path}")
        arr = arr.astype(np.uint16)
    return np.ascontiguousarray(arr)


def write_png_uint16(path: PathLike, array: np.ndarray) -> None:
    """Write a uint16 H×W array as a 16-bit grayscale PNG."""
    from PIL import Image

    arr = np.asarray(array)
    if arr.dtype != np.uint16 or arr.ndim != 2:
        raise ValueError(f"write_png_uint16 expects uint16 H×W, got {arr.dtype} {arr.shape}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(p)


def read_mask_png(path: PathLike) -> np.ndarray:
    """Read an 8-bit grayscale mask PNG (e.g. ``mask0nocc.png``). Returns uint8 H×W (0..255, as stored)."""
    img = _open_pil(path)
    if img.mode in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
        raise DatasetError(f"expected an 8-bit mask, got 16-bit mode {img.mode!r}: {path}")
    return np.ascontiguousarray(np.asarray(img.convert("L")))


# ----------------------------------------------------------------------------------------------------------
# Calibration
# ----------------------------------------------------------------------------------------------------------


def _parse_number(text: str) -> int | float | str:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_calib(path: PathLike) -> dict[str, Any]:
    """Read a Middlebury/ETH3D ``calib.txt`` (``key=value`` lines).

    Returns:
        dict with ``cam0``/``cam1`` as float64 3×3 arrays (``[f 0 cx; 0 f cy; 0 0 1]``) and the other keys
        (``doffs``, ``baseline`` in mm, ``width``, ``height``, ``ndisp``, ``vmin``, ...) as int/float.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read calibration {p}: {exc}") from exc
    out: dict[str, Any] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if "=" not in line:
            raise DatasetError(f"bad line {lineno} in calibration {p}: {line!r} (expected key=value)")
        key, value = (s.strip() for s in line.split("=", 1))
        if value.startswith("["):
            rows = value.strip("[]").split(";")
            try:
                mat = np.array([[float(v) for v in r.split()] for r in rows], dtype=np.float64)
            except ValueError as exc:
                raise DatasetError(f"bad matrix for {key!r} in calibration {p}: {value!r}") from exc
            if mat.shape != (3, 3):
                raise DatasetError(f"{key!r} in calibration {p} is not 3x3: {value!r}")
            out[key] = mat
        else:
            out[key] = _parse_number(value)
    return out


def write_calib(path: PathLike, calib: dict[str, Any]) -> None:
    """Write a Middlebury/ETH3D ``calib.txt`` from a dict as returned by :func:`read_calib`."""
    lines = []
    for key, value in calib.items():
        if isinstance(value, np.ndarray):
            rows = "; ".join(" ".join(f"{v:g}" for v in row) for row in value)
            lines.append(f"{key}=[{rows}]")
        else:
            lines.append(f"{key}={value}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_kitti_calib(path: PathLike) -> dict[str, Any]:
    """Read a KITTI-style calibration file (``key: v1 v2 ...`` lines; KITTI 2012/2015, DrivingStereo).

    Returns:
        dict of float64 arrays; 12 values become 3×4 (projection ``P*``), 9 values 3×3 (``K_*``, ``R*``);
        lines with non-numeric values (e.g. ``calib_time``) are kept as strings.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    out: dict[str, Any] = {}
    for line in p.read_text(encoding="utf-8", errors="replace").splitlines():
        if ":" not in line:
            continue
        key, value = (s.strip() for s in line.split(":", 1))
        try:
            vals = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            out[key] = value
            continue
        if vals.size == 12:
            vals = vals.reshape(3, 4)
        elif vals.size == 9:
            vals = vals.reshape(3, 3)
        out[key] = vals
    return out


def read_json(path: PathLike) -> Any:
    """Read a JSON file, raising :class:`DatasetError` with the file name on failure."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"cannot parse JSON {p}: {exc}") from exc


# ----------------------------------------------------------------------------------------------------------
# Depth <-> disparity
# ----------------------------------------------------------------------------------------------------------


def depth_to_disparity(depth: np.ndarray, fx_baseline: float, min_depth: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """d = fx·B / Z. ``fx_baseline`` is focal (px) × baseline in the unit of ``depth``.

    Returns ``(disparity, valid)``; pixels with non-finite depth or depth <= ``min_depth`` are invalid (d = 0).
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > max(min_depth, 0.0))
    disp = np.zeros(depth.shape, dtype=np.float32)
    np.divide(np.float32(fx_baseline), depth, out=disp, where=valid)
    return disp, valid


def disparity_to_depth(disparity: np.ndarray, fx_baseline: float, valid: np.ndarray | None = None) -> np.ndarray:
    """Z = fx·B / d (float32); invalid or non-positive disparities give +inf."""
    disp = np.asarray(disparity, dtype=np.float32)
    ok = disp > 0 if valid is None else (np.asarray(valid, bool) & (disp > 0))
    depth = np.full(disp.shape, np.inf, dtype=np.float32)
    np.divide(np.float32(fx_baseline), disp, out=depth, where=ok)
    return depth


# ----------------------------------------------------------------------------------------------------------
# Disparity encodings
# ----------------------------------------------------------------------------------------------------------


def _valid_or_positive(disp: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    ok = np.isfinite(disp) & (disp > 0)
    return ok if valid is None else ok & np.asarray(valid, dtype=bool)


def _check_single(arr: np.ndarray, path: PathLike, what: str) -> None:
    if arr.ndim != 2:
        raise DatasetError(f"{what} must be single-channel H×W, got shape {arr.shape}: {path}")


def _read_pfm_disp(path: PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
    arr = read_pfm(path)
    if arr.ndim == 3:
        arr = arr[:, :, 0]
    valid = np.isfinite(arr)
    disp = np.where(valid, arr, 0).astype(np.float32)
    return disp, valid


def _write_pfm_disp(path: PathLike, disp: np.ndarray, valid: np.ndarray | None, little_endian: bool = True, **_):
    d = np.asarray(disp, dtype=np.float32).copy()
    if valid is not None:
        d[~np.asarray(valid, bool)] = np.inf
    write_pfm(path, d, little_endian=little_endian)


def _read_npy_disp(path: PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
    arr = read_npy(path)
    _check_single(arr, path, "disparity")
    valid = np.isfinite(arr) & (arr > 0)
    return np.where(valid, arr, 0).astype(np.float32), valid


def _write_npy_disp(path: PathLike, disp: np.ndarray, valid: np.ndarray | None, **_: Any) -> None:
    d = np.asarray(disp, dtype=np.float32).copy()
    if valid is not None:
        d[~np.asarray(valid, bool)] = 0
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.save(path, d)


def read_npy(path: PathLike) -> np.ndarray:
    """Read a numeric ``.npy`` array as float32 (no pickles); :class:`DatasetError` naming the file on failure."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"file not found: {p}")
    try:
        arr = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"cannot read .npy file {p}: {exc} (corrupt or truncated?)") from exc
    return np.asarray(arr, dtype=np.float32)


def _scaled_uint16(scale: float) -> tuple[Callable, Callable]:
    def read(path: PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
        raw = read_png_uint16(path)
        valid = raw > 0
        return (raw.astype(np.float32) / np.float32(scale)), valid

    def write(path: PathLike, disp: np.ndarray, valid: np.ndarray | None, **_: Any) -> None:
        d = np.asarray(disp, dtype=np.float64)
        ok = _valid_or_positive(d, valid)
        v = np.round(np.where(ok, d, 0) * scale)
        ok &= v <= 65535  # not representable: written as invalid (0)
        raw = np.zeros(d.shape, dtype=np.uint16)
        raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
        write_png_uint16(path, raw)

    return read, write


_KITTI_R, _KITTI_W = _scaled_uint16(256.0)
_DS_FULL_R, _DS_FULL_W = _scaled_uint16(128.0)
_IS2K_R, _IS2K_W = _scaled_uint16(100.0)
_CRE_R, _CRE_W = _scaled_uint16(32.0)


def _read_fsd(path: PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
    img = _open_pil(path)
    if img.mode not in ("RGB", "RGBA"):
        raise DatasetError(f"FSD disparity must be an 8-bit RGB PNG, got mode {img.mode!r}: {path}")
    rgb = np.asarray(img)[:, :, :3].astype(np.int64)
    v = rgb[:, :, 0] * 65025 + rgb[:, :, 1] * 255 + rgb[:, :, 2]
    disp = (v / 1000.0).astype(np.float32)
    return disp, disp > 0


def _write_fsd(path: PathLike, disp: np.ndarray, valid: np.ndarray | None, **_: Any) -> None:
    from PIL import Image

    d = np.asarray(disp, dtype=np.float64)
    ok = _valid_or_positive(d, valid)
    v = np.zeros(d.shape, dtype=np.int64)
    v[ok] = np.clip(np.round(d[ok] * 1000.0), 1, 255 * 65025 + 254 * 255 + 254)
    rgb = np.stack([v // 65025, (v % 65025) // 255, v % 255], axis=-1).astype(np.uint8)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rgb).save(p)


def _need(kw: dict[str, Any], key: str, encoding: str) -> float:
    if kw.get(key) is None:
        raise ValueError(f"encoding {encoding!r} needs {key}=")
    return float(kw[key])


def _read_fallingthings(path: PathLike, fx: float | None = None, baseline: float = 0.06, **kw):
    fx = _need({"fx": fx}, "fx", "fallingthings")
    raw = read_png_uint16(path).astype(np.float32)
    return depth_to_disparity(raw * np.float32(1e-4), fx * baseline)


def _write_fallingthings(path, disp, valid, fx: float | None = None, baseline: float = 0.06, **_):
    fx = _need({"fx": fx}, "fx", "fallingthings")
    depth = disparity_to_depth(disp, fx * baseline, _valid_or_positive(np.asarray(disp), valid))
    v = np.round(np.where(np.isfinite(depth), depth, 0) / 1e-4)
    ok = np.isfinite(depth) & (v <= 65535)  # deeper than 6.5535 m: written as invalid (0)
    raw = np.zeros(depth.shape, dtype=np.uint16)
    raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
    write_png_uint16(path, raw)


def _read_vkitti2(path: PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "vkitti2")
    baseline = _need({"baseline": baseline}, "baseline", "vkitti2")
    raw = read_png_uint16(path)
    depth = raw.astype(np.float32) / np.float32(100.0)
    depth[raw >= 65535] = np.inf  # far plane (sky): no usable disparity
    return depth_to_disparity(depth, fx * baseline)


def _write_vkitti2(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "vkitti2")
    baseline = _need({"baseline": baseline}, "baseline", "vkitti2")
    depth = disparity_to_depth(disp, fx * baseline, _valid_or_positive(np.asarray(disp), valid))
    raw = np.full(depth.shape, 65535, dtype=np.uint16)
    ok = np.isfinite(depth)
    raw[ok] = np.clip(np.round(depth[ok] * 100.0), 1, 65534).astype(np.uint16)
    write_png_uint16(path, raw)


def _read_tartanair(path: PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "tartanair")
    baseline = _need({"baseline": baseline}, "baseline", "tartanair")
    depth = read_npy(path)
    _check_single(depth, path, "TartanAir depth")
    return depth_to_disparity(depth, fx * baseline)


def _write_tartanair(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "tartanair")
    baseline = _need({"baseline": baseline}, "baseline", "tartanair")
    depth = disparity_to_depth(disp, fx * baseline, _valid_or_positive(np.asarray(disp), valid))
    depth[~np.isfinite(depth)] = 1e4  # TartanAir stores sky as a very large finite depth
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.save(path, depth.astype(np.float32))


def _read_dynamic_replica(path: PathLike, fx_baseline: float | None = None, **_):
    fxb = _need({"fx_baseline": fx_baseline}, "fx_baseline", "dynamic-replica")
    raw = read_png_uint16(path)
    depth = raw.view(np.float16).astype(np.float32)
    return depth_to_disparity(depth, fxb, min_depth=1e-5)


def _write_dynamic_replica(path, disp, valid, fx_baseline: float | None = None, **_):
    fxb = _need({"fx_baseline": fx_baseline}, "fx_baseline", "dynamic-replica")
    depth = disparity_to_depth(disp, fxb, _valid_or_positive(np.asarray(disp), valid))
    depth[~np.isfinite(depth)] = 0.0
    write_png_uint16(path, depth.astype(np.float16).view(np.uint16))


def _read_uasol(path: PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "uasol")
    baseline = _need({"baseline": baseline}, "baseline", "uasol")
    raw = read_png_uint16(path)
    return depth_to_disparity(raw.astype(np.float32) / np.float32(1000.0), fx * baseline)


def _write_uasol(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = _need({"fx": fx}, "fx", "uasol")
    baseline = _need({"baseline": baseline}, "baseline", "uasol")
    depth = disparity_to_depth(disp, fx * baseline, _valid_or_positive(np.asarray(disp), valid))
    v = np.round(np.where(np.isfinite(depth), depth, 0) * 1000.0)
    ok = np.isfinite(depth) & (v <= 65535)
    raw = np.zeros(depth.shape, dtype=np.uint16)
    raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
    write_png_uint16(path, raw)


#: name → (reader, writer). Reader: ``(path, **params) -> (disp, valid)``;
#: writer: ``(path, disp, valid, **params) -> None``.
DISPARITY_ENCODINGS: dict[str, tuple[Callable[..., tuple[np.ndarray, np.ndarray]], Callable[..., None]]] = {
    "pfm": (_read_pfm_disp, _write_pfm_disp),
    "npy": (_read_npy_disp, _write_npy_disp),
    "kitti": (_KITTI_R, _KITTI_W),
    "drivingstereo-half": (_KITTI_R, _KITTI_W),
    "drivingstereo-full": (_DS_FULL_R, _DS_FULL_W),
    "instereo2k": (_IS2K_R, _IS2K_W),
    "crestereo": (_CRE_R, _CRE_W),
    "fsd": (_read_fsd, _write_fsd),
    "fallingthings": (_read_fallingthings, _write_fallingthings),
    "vkitti2": (_read_vkitti2, _write_vkitti2),
    "tartanair": (_read_tartanair, _write_tartanair),
    "dynamic-replica": (_read_dynamic_replica, _write_dynamic_replica),
    "uasol": (_read_uasol, _write_uasol),
}


def read_disparity(path: PathLike, encoding: str, **params: Any) -> tuple[np.ndarray, np.ndarray]:
    """Read ground truth in one of :data:`DISPARITY_ENCODINGS` and decode it to disparity in pixels.

    Args:
        path: the GT file.
        encoding: encoding name (see the module docstring).
        **params: camera values for depth encodings: ``fx`` (px) and ``baseline`` (m) for ``fallingthings``,
            ``vkitti2``, ``tartanair``, ``uasol``; ``fx_baseline`` for ``dynamic-replica``.

    Returns:
        ``(disparity float32 H×W px, 0 where invalid; valid bool H×W)``.
    """
    try:
        reader = DISPARITY_ENCODINGS[encoding][0]
    except KeyError:
        raise ValueError(f"unknown disparity encoding {encoding!r}; known: {sorted(DISPARITY_ENCODINGS)}") from None
    disp, valid = reader(path, **params)
    disp = np.ascontiguousarray(disp, dtype=np.float32)
    valid = np.ascontiguousarray(valid, dtype=bool)
    disp[~valid] = 0.0
    return disp, valid


def write_disparity(
    path: PathLike, disparity: np.ndarray, encoding: str, valid: np.ndarray | None = None, **params: Any
) -> None:
    """Encode a float disparity map (px) in one of :data:`DISPARITY_ENCODINGS` and write it.

    Pixels where ``valid`` is False (or the disparity is not finite or <= 0 for the integer encodings) are
    written as the encoding's invalid marker. Depth encodings take the same camera ``params`` as the reader.
    """
    try:
        writer = DISPARITY_ENCODINGS[encoding][1]
    except KeyError:
        raise ValueError(f"unknown disparity encoding {encoding!r}; known: {sorted(DISPARITY_ENCODINGS)}") from None
    writer(path, np.asarray(disparity, dtype=np.float32), valid, **params)
