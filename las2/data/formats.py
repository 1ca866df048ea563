"""Readers and writers for the image, disparity, depth and calibration files of the stereo datasets.

Every reader raises :class:`las2.errors.DatasetError` naming the file when it is missing, truncated or not in
the expected format. Disparity readers return ``(disparity, valid)``: ``disparity`` is float32 H×W in pixels of
the left view with 0 where there is no ground truth, ``valid`` is bool H×W.

Generic disparity encodings (:class:`Encoding`, used through :func:`read_encoded` / :func:`write_encoded`): ``pfm``
(:data:`PFM_DISPARITY`), ``npy`` (:data:`NPY_DISPARITY`) and uint16 PNG with a scale (:func:`scaled_uint16`). Each
dataset's own encoding lives in its reader module; :data:`las2.data.readers.DISPARITY_ENCODINGS` names them all.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from las2.errors import DatasetError
from las2.inference.image_input import IMAGE_SUFFIXES  # noqa: F401  (re-exported for the dataset readers)
from las2.inference.image_input import read_image as _read_image_file

PathLike = str | os.PathLike

__all__ = [
    "read_image",
    "write_image",
    "read_pfm",
    "write_pfm",
    "read_png_uint16",
    "write_png_uint16",
    "read_calib",
    "write_calib",
    "read_kitti_calib",
    "Encoding",
    "read_encoded",
    "write_encoded",
    "scaled_uint16",
    "PFM_DISPARITY",
    "NPY_DISPARITY",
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
    """Read an 8- or 16-bit PNG/JPG/WebP/PPM image as uint8 RGB H×W×3: :func:`las2.inference.image_input.read_image`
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
# Disparity encodings (the generic ones; each dataset's own lives in its reader module)
# ----------------------------------------------------------------------------------------------------------


class Encoding(NamedTuple):
    """A disparity file encoding: ``read(path, **params) -> (disparity px, valid)`` and
    ``write(path, disparity, valid, **params) -> None``. Use it through :func:`read_encoded` / :func:`write_encoded`."""

    read: Callable[..., tuple[np.ndarray, np.ndarray]]
    write: Callable[..., None]


def read_encoded(path: PathLike, encoding: Encoding, **params: Any) -> tuple[np.ndarray, np.ndarray]:
    """Read ground truth stored with ``encoding`` and decode it to disparity in pixels.

    Returns:
        ``(disparity float32 H×W px, 0 where invalid; valid bool H×W)``, both C-contiguous.
    """
    disp, valid = encoding.read(path, **params)
    disp = np.ascontiguousarray(disp, dtype=np.float32)
    valid = np.ascontiguousarray(valid, dtype=bool)
    disp[~valid] = 0.0
    return disp, valid


def write_encoded(
    path: PathLike, disparity: np.ndarray, encoding: Encoding, valid: np.ndarray | None = None, **params: Any
) -> None:
    """Encode a float disparity map (px) with ``encoding`` and write it; pixels where ``valid`` is False (or the
    disparity is not finite or <= 0 for the integer encodings) get the encoding's invalid marker."""
    encoding.write(path, np.asarray(disparity, dtype=np.float32), valid, **params)


def valid_or_positive(disp: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Pixels an encoder may write: finite, > 0, and inside ``valid`` when given."""
    ok = np.isfinite(disp) & (disp > 0)
    return ok if valid is None else ok & np.asarray(valid, dtype=bool)


def check_single_channel(arr: np.ndarray, path: PathLike, what: str) -> None:
    """Raise :class:`DatasetError` naming ``path`` unless ``arr`` is H×W."""
    if arr.ndim != 2:
        raise DatasetError(f"{what} must be single-channel H×W, got shape {arr.shape}: {path}")


def need_param(kw: dict[str, Any], key: str, encoding: str) -> float:
    """``kw[key]`` as a float; ValueError naming the encoding when it is missing."""
    if kw.get(key) is None:
        raise ValueError(f"encoding {encoding!r} needs {key}=")
    return float(kw[key])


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
    check_single_channel(arr, path, "disparity")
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


def scaled_uint16(scale: float) -> Encoding:
    """The uint16 PNG encoding d = v / ``scale``, v = 0 invalid (values above 65535 are written as invalid)."""

    def read(path: PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
        raw = read_png_uint16(path)
        valid = raw > 0
        return (raw.astype(np.float32) / np.float32(scale)), valid

    def write(path: PathLike, disp: np.ndarray, valid: np.ndarray | None, **_: Any) -> None:
        d = np.asarray(disp, dtype=np.float64)
        ok = valid_or_positive(d, valid)
        v = np.round(np.where(ok, d, 0) * scale)
        ok &= v <= 65535  # not representable: written as invalid (0)
        raw = np.zeros(d.shape, dtype=np.uint16)
        raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
        write_png_uint16(path, raw)

    return Encoding(read, write)


#: ``pfm``: float32 PFM, non-finite = invalid.
PFM_DISPARITY = Encoding(_read_pfm_disp, _write_pfm_disp)
#: ``npy``: float32 ``.npy`` disparity in px, non-finite or <= 0 = invalid.
NPY_DISPARITY = Encoding(_read_npy_disp, _write_npy_disp)
