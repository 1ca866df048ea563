"""Validity masks for teacher pseudo-labels (stage 3), on numpy arrays.

Every mask is a bool H×W array that is **True where the pseudo-label is kept**. Disparities are float32 H×W in
pixels of the image they belong to (left-view disparity for the left image, right-view for the right image).

- :func:`lr_consistency_mask` (M_LR): keeps ``|D_L(x) − D_R(x − D_L(x))| < 1 px``. ``D_R`` is sampled with
  linear interpolation along the row; pixels whose match falls outside the right image are dropped.
- :func:`edge_mask` (M_edge): drops pixels whose disparity gradient ``‖∇D‖₁`` is above its per-image 90th
  percentile while the image gradient ``‖∇I‖₁`` is below its 90th percentile (a disparity edge the image does
  not support: teacher bleeding), then erodes the kept mask with a 3×3 kernel. "Below" includes ties (≤), so
  an image whose 90th gradient percentile is 0 (large flat areas) still counts its flat pixels as low.
  Gradients are central differences (``numpy.gradient``, one-sided at the border) of the disparity and of the grey image
  (mean of R, G, B in 0..255); ``‖·‖₁ = |∂x| + |∂y|``. The erosion treats pixels outside the image as kept.
- :func:`disparity_edge_mask`: a variant for classical teachers (no image term): drops pixels whose disparity
  gradient is above its per-image percentile, then erodes the kept mask the same way.
- :func:`agreement_mask`: keeps pixels where two disparities of the same view agree within a tolerance.
- :func:`sky_mask_heuristic` (M_sky, built-in): see its docstring. A user-supplied sky mask (for example a
  segmentation model's output) replaces it in :mod:`las2.train.pseudo_label`.
"""

from __future__ import annotations

import numpy as np


def warp_right_to_left(disp_right: np.ndarray, disp_left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``W(D_R, D_L)``: sample the right-view disparity at ``x − D_L(x)`` on each row (linear interpolation).

    Returns ``(warped, inside)``: float32 H×W and bool H×W (False where ``x − D_L`` leaves ``[0, W−1]`` or
    ``D_L`` is not finite; ``warped`` is NaN there).
    """
    h, w = disp_left.shape
    if disp_right.shape != (h, w):
        raise ValueError(f"left/right disparity shapes differ: {disp_left.shape} vs {disp_right.shape}")
    xs = np.arange(w, dtype=np.float64)[None, :] - disp_left.astype(np.float64)
    inside = np.isfinite(xs) & (xs >= 0) & (xs <= w - 1)
    xs_c = np.where(inside, xs, 0.0)
    x0 = np.floor(xs_c).astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    t = xs_c - x0
    rows = np.arange(h)[:, None]
    dr = disp_right.astype(np.float64)
    warped = (1 - t) * dr[rows, x0] + t * dr[rows, x1]
    warped = np.where(inside, warped, np.nan).astype(np.float32)
    return warped, inside


def lr_consistency_mask(disp_left: np.ndarray, disp_right: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """M_LR: True where ``|D_L − W(D_R, D_L)| < threshold`` (px). NaN/inf and out-of-view pixels are False."""
    warped, inside = warp_right_to_left(disp_right, disp_left)
    with np.errstate(invalid="ignore"):
        diff = np.abs(disp_left.astype(np.float32) - warped)
        return inside & np.isfinite(diff) & (diff < threshold)


def gradient_l1(a: np.ndarray) -> np.ndarray:
    """``|∂a/∂x| + |∂a/∂y|`` of an H×W array with central differences (float32 H×W)."""
    a = a.astype(np.float32)
    if min(a.shape) < 2:
        return np.zeros_like(a)
    gy, gx = np.gradient(a)
    return np.abs(gx) + np.abs(gy)


def gray(image: np.ndarray) -> np.ndarray:
    """Grey level of an H×W×3 (or H×W) image: the mean of its channels, float32 in the image's units."""
    image = np.asarray(image, dtype=np.float32)
    return image.mean(axis=2) if image.ndim == 3 else image


def erode(mask: np.ndarray, size: int = 3) -> np.ndarray:
    """Binary erosion with a ``size``×``size`` square; pixels outside the image count as True."""
    if size <= 1:
        return mask.copy()
    r = size // 2
    padded = np.pad(mask, r, mode="constant", constant_values=True)
    h, w = mask.shape
    out = np.ones_like(mask, dtype=bool)
    for dy in range(size):
        for dx in range(size):
            out &= padded[dy : dy + h, dx : dx + w]
    return out


def edge_mask(disp: np.ndarray, image: np.ndarray, percentile: float = 90.0, erosion: int = 3) -> np.ndarray:
    """M_edge: drop ``‖∇D‖₁ > P(‖∇D‖₁)`` where ``‖∇I‖₁ ≤ P(‖∇I‖₁)``, then erode the kept mask.

    ``disp``: float32 H×W px; ``image``: H×W×3 RGB (0..255) of the same view. Percentiles are per image, over
    finite values. Returns bool H×W (True = kept).
    """
    g_d = gradient_l1(np.where(np.isfinite(disp), disp, 0.0))
    g_i = gradient_l1(gray(image))
    if g_d.shape != g_i.shape:
        raise ValueError(f"disparity {disp.shape} and image {image.shape[:2]} sizes differ")
    t_d = np.percentile(g_d, percentile)
    t_i = np.percentile(g_i, percentile)
    drop = (g_d > t_d) & (g_i <= t_i)  # "≤": in flat images the percentile is 0 and ties must count as low
    return erode(~drop, erosion)


def disparity_edge_mask(disp: np.ndarray, percentile: float = 90.0, erosion: int = 3) -> np.ndarray:
    """Drop ``‖∇D‖₁ > P(‖∇D‖₁)`` whatever the image does, then erode the kept mask (bool H×W, True = kept)."""
    g_d = gradient_l1(np.where(np.isfinite(disp), disp, 0.0))
    return erode(g_d <= np.percentile(g_d, percentile), erosion)


def agreement_mask(disp_a: np.ndarray, disp_b: np.ndarray, tolerance: float = 1.0) -> np.ndarray:
    """True where both disparities (float32 H×W px) are finite and ``|D_a − D_b| < tolerance`` px."""
    if disp_a.shape != disp_b.shape:
        raise ValueError(f"disparity shapes differ: {disp_a.shape} vs {disp_b.shape}")
    with np.errstate(invalid="ignore"):
        return np.isfinite(disp_a) & np.isfinite(disp_b) & (np.abs(disp_a - disp_b) < tolerance)


def box_mean(a: np.ndarray, size: int) -> np.ndarray:
    """Mean over a ``size``×``size`` window (edge-replicated), float32 H×W, via an integral image."""
    r = size // 2
    p = np.pad(a.astype(np.float64), r, mode="edge")
    c = np.pad(p.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    h, w = a.shape
    s = c[size : size + h, size : size + w] - c[:h, size : size + w] - c[size : size + h, :w] + c[:h, :w]
    return (s / (size * size)).astype(np.float32)


def sky_mask_heuristic(
    image: np.ndarray,
    disp: np.ndarray,
    *,
    texture: float = 3.0,
    min_brightness: float = 90.0,
    relative_disp: float = 0.1,
    min_disp: float = 1.0,
) -> np.ndarray:
    """Built-in M_sky (True = not sky). A heuristic, not a segmentation model; documented rule:

    A pixel is a sky *candidate* when all hold:

    1. smooth: the 5×5 mean of ``‖∇I‖₁`` of the grey image is below ``texture`` grey levels;
    2. bright and not reddish: grey level ≥ ``min_brightness`` and blue ≥ red − 10 (blue or grey/white sky);
    3. far: the teacher disparity is below ``max(min_disp, relative_disp × median(finite D))`` px.

    Sky = the candidate pixels 8-connected to a candidate pixel of the **top image row**. Indoor scenes with no
    candidate region touching the top row keep every pixel.
    """
    from skimage.measure import label

    img = np.asarray(image, dtype=np.float32)
    g = gray(img)
    smooth = box_mean(gradient_l1(g), 5) < texture
    if img.ndim == 3 and img.shape[2] >= 3:
        colour = (g >= min_brightness) & (img[..., 2] >= img[..., 0] - 10.0)
    else:
        colour = g >= min_brightness
    finite = np.isfinite(disp)
    med = float(np.median(disp[finite])) if finite.any() else 0.0
    far = finite & (disp < max(min_disp, relative_disp * med))
    cand = smooth & colour & far
    if not cand[0].any():
        return np.ones_like(cand, dtype=bool)
    labels = label(cand, connectivity=2)
    top = np.unique(labels[0][labels[0] > 0])
    sky = np.isin(labels, top)
    return ~sky


def kept_fraction(mask: np.ndarray) -> float:
    """Fraction of True pixels in a bool mask (0 for an empty array)."""
    return float(mask.mean()) if mask.size else 0.0
