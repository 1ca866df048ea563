"""Training augmentation for stereo samples: random rescaling, vertical flip, random crop (with padding) and
photometric perturbations.

All functions take a sample dict (see :mod:`las2.data`) and a ``numpy.random.Generator``; the trainer seeds that
generator per sample (``(seed, epoch, index)``, :class:`las2.train.batches.KeyedDataset`), so augmentation is
reproducible whatever the number of loader workers; :class:`las2.train.dataset_specs.StageTransform` chains them.

Geometry is changed by :func:`random_scale` (both views resized by the same factors, disparity multiplied by
the horizontal factor), :func:`random_vflip` (both views flipped upside down, which keeps a
rectified pair rectified) and :func:`random_crop` (the same window of images and every ground-truth map);
:func:`random_scale_crop` is those three in one pass that resizes only the crop window (what the trainer
uses: the same random draws and output, several times faster on large images); photometric
functions change only ``left`` and ``right``.

Stage-2 photometric defaults (:class:`PhotometricConfig`): colour jitter with brightness and contrast factors in
[0.4, 1.6], saturation in [0, 1.6] and hue shifts of ±0.25 of a turn (applied in random order), gamma in
[0.7, 1.5], an optional 5×5 Gaussian blur (probability 0.5, σ in [0.1, 2]); the same parameters for both views,
except with probability 0.2, when each view draws its own ("asymmetric"). These ranges are this project's
choice for "large" jitter; they are arguments, not constants of the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["PhotometricConfig", "random_crop", "random_scale", "random_scale_crop", "random_vflip", "photometric"]

_GT_KEYS = ("disparity", "valid", "nonocc", "disparity_right")


def random_crop(sample: dict[str, Any], size: tuple[int, int], rng: np.random.Generator) -> dict[str, Any]:
    """Crop a random ``size = (height, width)`` window from images and ground truth alike.

    Images smaller than the crop are first padded at the bottom/right with zeros; padded pixels get
    ``valid = False`` and ``nonocc = False`` and disparity 0. The crop window is recorded in
    ``meta["crop"] = (y0, x0, height, width)`` (coordinates in the padded image) and the padding in
    ``meta["pad"] = (bottom, right)``.

    Returns:
        a new sample dict (input arrays are not modified).
    """
    ch, cw = int(size[0]), int(size[1])
    h, w = sample["left"].shape[:2]
    pad_b, pad_r = max(0, ch - h), max(0, cw - w)
    out = dict(sample)
    out["meta"] = dict(sample.get("meta") or {})
    has_gt = sample.get("disparity") is not None
    if has_gt and sample.get("valid") is None:
        out["valid"] = np.isfinite(sample["disparity"])
    y0 = int(rng.integers(0, h + pad_b - ch + 1))
    x0 = int(rng.integers(0, w + pad_r - cw + 1))

    def crop(arr: np.ndarray | None, fill: Any) -> np.ndarray | None:
        if arr is None:
            return None
        if pad_b or pad_r:
            widths = ((0, pad_b), (0, pad_r)) + ((0, 0),) * (arr.ndim - 2)
            arr = np.pad(arr, widths, mode="constant", constant_values=fill)
        return np.ascontiguousarray(arr[y0 : y0 + ch, x0 : x0 + cw])

    out["left"] = crop(sample["left"], 0)
    out["right"] = crop(sample["right"], 0)
    for key in _GT_KEYS:
        if key in out and out[key] is not None:
            fill = False if out[key].dtype == bool else 0
            out[key] = crop(out[key], fill)
    out["meta"]["crop"] = (y0, x0, ch, cw)
    out["meta"]["pad"] = (pad_b, pad_r)
    return out


def _resize_image(
    img: np.ndarray, height: int, width: int, box: tuple[float, float, float, float] | None = None
) -> np.ndarray:
    """Bilinear resize of an H×W×C (or H×W) uint8 or float image to ``height``×``width``.

    ``box = (left, top, right, bottom)``: resize only that region of the source (pixel-edge coordinates); with
    ``box = (x0·W/W', y0·H/H', (x0 + width)·W/W', (y0 + height)·H/H')`` the result is the window
    ``[y0 : y0 + height, x0 : x0 + width]`` of the whole image resized to H'×W' (PIL's filter reads the source
    pixels around the box, not only those inside).
    """
    from PIL import Image

    if img.dtype == np.uint8:
        if img.ndim == 3 and img.shape[2] not in (3, 4):
            return np.stack([_resize_image(img[..., c], height, width, box) for c in range(img.shape[2])], axis=-1)
        return np.asarray(Image.fromarray(img).resize((width, height), Image.BILINEAR, box=box))
    img = np.asarray(img, dtype=np.float32)
    if img.ndim == 3:
        return np.stack([_resize_image(img[..., c], height, width, box) for c in range(img.shape[2])], axis=-1)
    return np.asarray(Image.fromarray(img, mode="F").resize((width, height), Image.BILINEAR, box=box))


def _nearest_indices(src: int, dst: int) -> np.ndarray:
    """Source index of each of ``dst`` output pixels (pixel centres aligned, nearest neighbour)."""
    return np.clip(np.floor((np.arange(dst) + 0.5) * src / dst).astype(np.int64), 0, src - 1)


def _draw_scaled_size(
    h: int,
    w: int,
    rng: np.random.Generator,
    scale_range: tuple[float, float],
    stretch: float,
    min_size: tuple[int, int] | None,
) -> tuple[int, int]:
    """The size :func:`random_scale` resizes an h×w sample to (draws one or two numbers from ``rng``)."""
    lo, hi = float(scale_range[0]), float(scale_range[1])
    if not 0 < lo <= hi:
        raise ValueError(f"scale_range must be 0 < min <= max, got {scale_range}")
    s = 2.0 ** rng.uniform(np.log2(lo), np.log2(hi))
    sx = s * 2.0 ** rng.uniform(-stretch, stretch) if stretch > 0 else s
    sy = s
    if min_size is not None:
        sy = max(sy, min_size[0] / h)
        sx = max(sx, min_size[1] / w)
    return max(1, int(round(h * sy))), max(1, int(round(w * sx)))


def random_scale(
    sample: dict[str, Any],
    rng: np.random.Generator,
    scale_range: tuple[float, float] = (0.75, 1.5),
    stretch: float = 0.0,
    min_size: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Resize both views by ``sy = s`` vertically and ``sx = s · 2^u`` horizontally, ``log2 s`` uniform in
    ``log2 scale_range`` and ``u`` uniform in ``[-stretch, stretch]``.

    Images are resized bilinearly; ``disparity`` (and ``disparity_right``) by nearest neighbour and multiplied by
    the actual horizontal factor (new width / old width), so sparse ground truth stays sparse and exact;
    ``valid`` and ``nonocc`` by nearest neighbour. ``min_size = (height, width)``: the factors are raised where
    needed so that the result is at least that large (a later crop then needs no padding). The factors are
    recorded in ``meta["scale"] = (sy, sx)``.
    """
    h, w = sample["left"].shape[:2]
    new_h, new_w = _draw_scaled_size(h, w, rng, scale_range, stretch, min_size)
    out = dict(sample)
    out["meta"] = dict(sample.get("meta") or {})
    if (new_h, new_w) == (h, w):
        out["meta"]["scale"] = (1.0, 1.0)
        return out
    out["left"] = _resize_image(sample["left"], new_h, new_w)
    out["right"] = _resize_image(sample["right"], new_h, new_w)
    factor_x = _resample_ground_truth(out, _nearest_indices(h, new_h), _nearest_indices(w, new_w), new_w / w)
    out["meta"]["scale"] = (new_h / h, factor_x)
    return out


def _resample_ground_truth(out: dict[str, Any], rows: np.ndarray, cols: np.ndarray, factor_x: float) -> float:
    """Replace every ground-truth map of ``out`` by ``map[rows][:, cols]`` (nearest-neighbour resampling),
    disparities multiplied by ``factor_x``; a missing ``valid`` is made from the finite disparities first.
    Returns ``factor_x``."""
    if out.get("disparity") is not None and out.get("valid") is None:
        out["valid"] = np.isfinite(out["disparity"])
    for key in _GT_KEYS:
        arr = out.get(key)
        if arr is None:
            continue
        arr = np.ascontiguousarray(arr[rows][:, cols])
        if key.startswith("disparity"):
            arr = (arr * np.float32(factor_x)).astype(np.float32)
        out[key] = arr
    return factor_x


def random_vflip(sample: dict[str, Any], rng: np.random.Generator, probability: float = 0.5) -> dict[str, Any]:
    """With ``probability``, flip both views and every ground-truth map upside down (``meta["vflip"]``)."""
    flip = bool(rng.random() < probability)
    out = dict(sample)
    out["meta"] = dict(sample.get("meta") or {})
    out["meta"]["vflip"] = flip
    if not flip:
        return out
    for key in ("left", "right", *_GT_KEYS):
        if out.get(key) is not None:
            out[key] = np.ascontiguousarray(out[key][::-1])
    return out


def random_scale_crop(
    sample: dict[str, Any],
    rng: np.random.Generator,
    size: tuple[int, int],
    scale_range: tuple[float, float] = (0.75, 1.5),
    stretch: float = 0.0,
    vflip: float = 0.0,
) -> dict[str, Any]:
    """``random_crop(random_vflip(random_scale(sample, …, min_size=size), vflip), size)`` in one pass.

    It draws the same random numbers in the same order and returns the same sample (the same ground truth and
    ``meta``; images within one grey level, from PIL's fixed-point rounding of the resampling weights), but
    resizes only the ``size = (height, width)`` window that the crop keeps
    instead of both whole views and every ground-truth map, and flips only that window. ``vflip`` is the flip
    probability (0: no flip drawn, as without :func:`random_vflip`).
    """
    ch, cw = int(size[0]), int(size[1])
    h, w = sample["left"].shape[:2]
    new_h, new_w = _draw_scaled_size(h, w, rng, scale_range, stretch, (ch, cw))
    if (new_h, new_w) == (h, w):  # nothing to resize (and maybe padding to do): the three steps as they are
        out = dict(sample)
        out["meta"] = {**(sample.get("meta") or {}), "scale": (1.0, 1.0)}
        if vflip > 0:
            out = random_vflip(out, rng, vflip)
        return random_crop(out, (ch, cw), rng)
    flip = bool(rng.random() < vflip) if vflip > 0 else None
    y0 = int(rng.integers(0, new_h - ch + 1))  # new_h ≥ ch and new_w ≥ cw: min_size rules out padding
    x0 = int(rng.integers(0, new_w - cw + 1))
    top = new_h - y0 - ch if flip else y0  # the window's first row in the unflipped resized image
    box = (x0 * w / new_w, top * h / new_h, (x0 + cw) * w / new_w, (top + ch) * h / new_h)
    out = dict(sample)
    out["meta"] = dict(sample.get("meta") or {})
    order = slice(None, None, -1) if flip else slice(None)
    for key in ("left", "right"):
        out[key] = np.ascontiguousarray(_resize_image(sample[key], ch, cw, box)[order])
    rows = _nearest_indices(h, new_h)[top : top + ch][order]
    cols = _nearest_indices(w, new_w)[x0 : x0 + cw]
    factor_x = _resample_ground_truth(out, rows, cols, new_w / w)
    out["meta"]["scale"] = (new_h / h, factor_x)
    if flip is not None:
        out["meta"]["vflip"] = flip
    out["meta"]["crop"] = (y0, x0, ch, cw)
    out["meta"]["pad"] = (0, 0)
    return out


@dataclass
class PhotometricConfig:
    """Ranges of the stage-2 photometric perturbations (see module docstring for the defaults).

    ``brightness``/``contrast``/``saturation`` are multiplicative factors, ``hue`` a shift in turns (1 = 360°),
    ``gamma`` the exponent of ``255·(x/255)^γ``; ``blur_prob`` the chance of a 5×5 Gaussian blur with σ in
    ``blur_sigma``; ``asymmetric_prob`` the chance that the two views get independent parameters.
    """

    brightness: tuple[float, float] = (0.4, 1.6)
    contrast: tuple[float, float] = (0.4, 1.6)
    saturation: tuple[float, float] = (0.0, 1.6)
    hue: tuple[float, float] = (-0.25, 0.25)
    gamma: tuple[float, float] | None = (0.7, 1.5)
    blur_prob: float = 0.5
    blur_sigma: tuple[float, float] = (0.1, 2.0)
    asymmetric_prob: float = 0.2


_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
_RGB2YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=np.float64)
_YIQ2RGB = np.linalg.inv(_RGB2YIQ)


def _draw(cfg: PhotometricConfig, rng: np.random.Generator) -> dict[str, Any]:
    return {
        "order": rng.permutation(4),
        "brightness": rng.uniform(*cfg.brightness),
        "contrast": rng.uniform(*cfg.contrast),
        "saturation": rng.uniform(*cfg.saturation),
        "hue": rng.uniform(*cfg.hue),
        "gamma": rng.uniform(*cfg.gamma) if cfg.gamma is not None else 1.0,
        "blur": rng.uniform(*cfg.blur_sigma) if rng.random() < cfg.blur_prob else 0.0,
    }


def _hue_matrix(turns: float) -> np.ndarray:
    """3×3 RGB matrix rotating chroma by ``turns`` in YIQ space (luma preserved)."""
    a = 2 * math.pi * turns
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    return (_YIQ2RGB @ rot @ _RGB2YIQ).astype(np.float32)


def _gaussian_blur5(img: np.ndarray, sigma: float) -> np.ndarray:
    """5×5 separable Gaussian blur with reflect padding. img H×W×3 float32."""
    k = np.exp(-0.5 * (np.arange(-2, 3, dtype=np.float64) / sigma) ** 2)
    k = (k / k.sum()).astype(np.float32)
    h, w = img.shape[:2]
    p = np.pad(img, ((2, 2), (0, 0), (0, 0)), mode="reflect")
    v = k[0] * p[0:h] + k[1] * p[1 : h + 1] + k[2] * p[2 : h + 2] + k[3] * p[3 : h + 3] + k[4] * p[4 : h + 4]
    p = np.pad(v, ((0, 0), (2, 2), (0, 0)), mode="reflect")
    return (
        k[0] * p[:, 0:w] + k[1] * p[:, 1 : w + 1] + k[2] * p[:, 2 : w + 2] + k[3] * p[:, 3 : w + 3]
        + k[4] * p[:, 4 : w + 4]
    )  # fmt: skip


def _apply(img: np.ndarray, prm: dict[str, Any]) -> np.ndarray:
    x = img.astype(np.float32)
    for op in prm["order"]:
        if op == 0:
            x = x * np.float32(prm["brightness"])
        elif op == 1:
            mean = np.float32((x @ _LUMA).mean())
            x = (x - mean) * np.float32(prm["contrast"]) + mean
        elif op == 2:
            gray = (x @ _LUMA)[:, :, None]
            x = (x - gray) * np.float32(prm["saturation"]) + gray
        else:
            x = x @ _hue_matrix(prm["hue"]).T
        np.clip(x, 0, 255, out=x)
    if prm["gamma"] != 1.0:
        x = np.float32(255.0) * np.power(x * np.float32(1 / 255.0), np.float32(prm["gamma"]))
    if prm["blur"] > 0:
        x = _gaussian_blur5(x, prm["blur"])
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def photometric(
    sample: dict[str, Any], rng: np.random.Generator, config: PhotometricConfig | None = None
) -> dict[str, Any]:
    """Apply colour jitter, gamma and optional blur to ``left`` and ``right``; ground truth is untouched.

    Both views get the same parameters, except with probability ``config.asymmetric_prob`` when each view
    draws its own. Parameters drawn are stored in ``meta["photometric"]``. Returns a new sample dict.
    """
    cfg = config or PhotometricConfig()
    asym = rng.random() < cfg.asymmetric_prob
    p_left = _draw(cfg, rng)
    p_right = _draw(cfg, rng) if asym else p_left
    out = dict(sample)
    out["meta"] = dict(sample.get("meta") or {})
    out["left"] = _apply(sample["left"], p_left)
    out["right"] = _apply(sample["right"], p_right)
    out["meta"]["photometric"] = {"asymmetric": bool(asym), "left": _summary(p_left), "right": _summary(p_right)}
    return out


def _summary(prm: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in prm.items() if k != "order"}
