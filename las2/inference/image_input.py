"""User images (files, PIL images, numpy arrays, tensors) → the RGB arrays the models take.

:func:`read_image` is the one image-file reader (predict, eval and the datasets), with one 16-bit rule
(:func:`sixteen_to_eight_bit`).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError

MIN_SIDE = 32

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp", ".ppm", ".bmp", ".tif", ".tiff")
"""File suffixes las2 reads as images (folders of pairs, dataset layouts, procedural textures)."""

_SIXTEEN_BIT_MODES = ("I;16", "I;16B", "I;16L", "I;16N", "I")


def sixteen_to_eight_bit(values: np.ndarray) -> np.ndarray:
    """The one 16-bit rule: v (0..65535) → round(v / 257) as uint8 (0..255; 257 = 65535 / 255).

    A 16-bit image thus gives exactly the pixels of its 8-bit version (the value an 8-bit export of the same
    image holds), everywhere: ``las2 predict``, :class:`las2.StereoMatcher`, ``las2 eval`` and the training data.
    Values outside 0..65535 (32-bit integer images) are clipped first.
    """
    v = np.clip(np.asarray(values, dtype=np.float64), 0, 65535)
    return np.round(v / 257.0).astype(np.uint8)


def read_image(path: str | Path, error: type[Exception] = InputError) -> np.ndarray:
    """Read an image file (PNG, JPEG, WebP, PPM, BMP, TIFF; 8 or 16 bit) as uint8 RGB H×W×3.

    The one image reader: ``las2 predict`` / :class:`las2.StereoMatcher` (through :func:`load_image`) and every
    dataset (through :func:`las2.data.formats.read_image`) read files with it, so they see the same pixels.
    Alpha is dropped, palettes expanded, grayscale tiled to 3 channels; 16-bit images follow
    :func:`sixteen_to_eight_bit` (round(v / 257)); float images (mode ``F``) are taken as 0..255, rounded.

    Raises ``error`` (:class:`InputError`; datasets pass :class:`las2.errors.DatasetError`) naming the file when
    it is missing, not an image, or truncated.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.exists():
        raise error(f"no such file: {path}")
    if not path.is_file():
        raise error(f"not a file: {path}")
    try:
        with Image.open(path) as image:
            image.load()  # decode now so that truncation is reported here, with the file name
            return pil_to_uint8(image)
    except UnidentifiedImageError:
        raise error(f"not an image file: {path}") from None
    except Image.DecompressionBombError:  # PIL refuses to decode above 2 × Image.MAX_IMAGE_PIXELS
        raise error(too_large_message(path)) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise error(f"cannot read image {path} (truncated or corrupt?): {exc}") from None


def too_large_message(path: str | Path) -> str:
    """Why an image above PIL's decoding limit (2 × ``PIL.Image.MAX_IMAGE_PIXELS``) cannot be read, in one
    sentence naming the file."""
    from PIL import Image

    limit = 2 * (Image.MAX_IMAGE_PIXELS or 0) / 1e6
    return (
        f"cannot read image {path}: it has more than {limit:.0f} Mpx, which PIL refuses to decode (a guard "
        "against decompression bombs); downscale it first"
    )


def pil_to_uint8(image: Any) -> np.ndarray:
    """PIL image of any common mode → uint8 RGB H×W×3 (16-bit: :func:`sixteen_to_eight_bit`)."""
    mode = image.mode
    if mode in _SIXTEEN_BIT_MODES:
        arr = sixteen_to_eight_bit(np.asarray(image))
    elif mode == "F":
        arr = np.round(np.clip(np.asarray(image, dtype=np.float64), 0, 255)).astype(np.uint8)
    elif mode in ("L", "1"):
        arr = np.asarray(image.convert("L"))
    elif mode == "RGB":
        arr = np.asarray(image)
    else:  # RGBA, LA, P, PA, CMYK, YCbCr, ...
        arr = np.asarray(image.convert("RGB"))
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    return np.ascontiguousarray(arr, dtype=np.uint8)


def load_image(path: str | Path, keep_uint8: bool = False) -> np.ndarray:
    """Read an image file (see :func:`read_image`) or a ``.npy`` array as RGB float32 H×W×3 in 0..255.

    16-bit images give round(v / 257) (:func:`sixteen_to_eight_bit`), the pixels ``las2 eval`` reads from the
    same file. With ``keep_uint8`` image files (and uint8/uint16 arrays) stay uint8 (see :func:`to_rgb`).
    Raises :class:`InputError` naming the file when it is missing, not an image, or truncated.
    """
    path = Path(path)
    if path.suffix.lower() == ".npy" and path.is_file():
        try:
            return array_to_rgb(np.load(path, allow_pickle=False), keep_uint8)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from exc
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read array {path}: {exc}") from exc
    pixels = read_image(path)
    return pixels if keep_uint8 else pixels.astype(np.float32)


def pil_to_rgb(image: Any, keep_uint8: bool = False) -> np.ndarray:
    """PIL image of any common mode → RGB float32 H×W×3 in 0..255 (the pixels of :func:`pil_to_uint8`; uint8
    with ``keep_uint8``)."""
    pixels = pil_to_uint8(image)
    return pixels if keep_uint8 else pixels.astype(np.float32)


def array_to_rgb(array: np.ndarray, keep_uint8: bool = False) -> np.ndarray:
    """numpy image → RGB float32 H×W×3 in 0..255.

    Accepts H×W (grayscale), H×W×1, H×W×3 (RGB) and H×W×4 (RGBA, alpha dropped); uint8 as is, uint16 by the
    16-bit rule (round(v / 257), :func:`sixteen_to_eight_bit`), floats taken as 0..255 (a warning is raised
    when a float image looks like it is in 0..1). With ``keep_uint8`` uint8 and uint16 input gives uint8
    (the same values); other dtypes still give float32.
    """
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise InputError(
            f"unexpected image shape {tuple(np.asarray(array).shape)}: expected H×W, H×W×1, H×W×3 or H×W×4"
        )
    if a.shape[2] == 4:
        a = a[..., :3]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    if a.dtype == np.uint8:
        out = a if keep_uint8 else a.astype(np.float32)
    elif a.dtype == np.uint16:
        out = sixteen_to_eight_bit(a)
        out = out if keep_uint8 else out.astype(np.float32)
    elif np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_:
        out = a.astype(np.float32)
        finite = out[np.isfinite(out)]
        if finite.size and finite.max() <= 1.0 and finite.max() > 0:
            warnings.warn("float image values are in 0..1; las2 expects 0..255 (multiply by 255)", stacklevel=3)
    else:
        raise InputError(f"unsupported image dtype {a.dtype}")
    return np.ascontiguousarray(out)


def tensor_to_rgb(tensor: Any, keep_uint8: bool = False) -> np.ndarray:
    """torch tensor C×H×W or 1×C×H×W (C = 1, 3 or 4; values 0..255) → RGB float32 H×W×3 (a uint8 tensor
    gives uint8 with ``keep_uint8``)."""
    t = tensor.detach().cpu()
    if t.dim() == 4:
        if t.shape[0] != 1:
            raise InputError(f"expected one image, got a batch of shape {tuple(t.shape)}; use predict_batch")
        t = t[0]
    if t.dim() == 2:
        t = t[None]
    if t.dim() != 3 or t.shape[0] not in (1, 3, 4):
        raise InputError(f"unexpected tensor shape {tuple(tensor.shape)}: expected C×H×W with C in (1, 3, 4)")
    import torch

    if keep_uint8 and t.dtype == torch.uint8:
        return array_to_rgb(t.permute(1, 2, 0).numpy(), keep_uint8=True)
    return array_to_rgb(t.permute(1, 2, 0).float().numpy())


def _is_tensor(image: Any) -> bool:
    import torch  # already imported (or being imported by another thread, which this waits for)

    return isinstance(image, torch.Tensor)


def to_rgb(image: Any, keep_uint8: bool = False) -> np.ndarray:
    """Any supported image input → RGB float32 H×W×3 in 0..255, checked to be at least 32×32.

    With ``keep_uint8`` the 8-bit sources — image files (16-bit ones through :func:`sixteen_to_eight_bit`),
    PIL images, uint8/uint16 arrays and uint8 tensors — stay uint8 H×W×3: the same values in a quarter of the
    memory (what :class:`las2.StereoMatcher` and ``las2 predict`` pass to the models). Float input stays float32.
    """
    import sys

    if isinstance(image, (str, Path)):
        rgb = load_image(image, keep_uint8)
    elif isinstance(image, np.ndarray):
        rgb = array_to_rgb(image, keep_uint8)
    elif "torch" in sys.modules and _is_tensor(image):  # a tensor means torch is imported: paths do not import it
        rgb = tensor_to_rgb(image, keep_uint8)
    elif hasattr(image, "mode") and hasattr(image, "size"):  # PIL image
        rgb = pil_to_rgb(image, keep_uint8)
    else:
        raise InputError(f"unsupported image input of type {type(image).__name__}")
    h, w = rgb.shape[:2]
    if h < MIN_SIDE or w < MIN_SIDE:
        raise InputError(f"image is {h}×{w} px; LAS2 needs at least {MIN_SIDE} px in each dimension")
    return rgb


def check_pair(left: np.ndarray, right: np.ndarray) -> None:
    """Raise :class:`InputError` unless the two views have the same height and width."""
    if left.shape[:2] != right.shape[:2]:
        raise InputError(
            f"left and right images differ in size: {left.shape[1]}×{left.shape[0]} vs "
            f"{right.shape[1]}×{right.shape[0]} (width×height); a rectified pair has equal sizes"
        )
