"""Colour-coded disparity and error images (uint8 H×W×3 RGB), without matplotlib, and the one colour rule.

:func:`colour_range` is the range every disparity image of las2 uses (``las2 predict``, video, ``las2 eval``'s
images, the demo, the server): the 1st–99th percentile of the valid disparities plus a margin, unless fixed.
"""

from __future__ import annotations

import numpy as np

# Polynomial fit of Google's Turbo colormap (degree 5 per channel), coefficients for x^0..x^5.
_TURBO = np.array(
    [
        [0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943],
        [0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604],
        [0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973],
    ]
)


def turbo(values: np.ndarray) -> np.ndarray:
    """Turbo colormap: values in [0, 1] (any shape) → uint8 RGB (shape + (3,))."""
    x = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
    rgb = np.empty(x.shape + (3,), dtype=np.uint8)
    for channel, coefficients in enumerate(_TURBO):  # Horner's rule, one channel at a time
        value = np.full_like(x, coefficients[5])
        for c in coefficients[4::-1]:
            value *= x
            value += c
        np.clip(value, 0.0, 1.0, out=value)
        rgb[..., channel] = value * 255.0 + 0.5
    return rgb


COLOUR_PERCENTILES = (1.0, 99.0)
"""Percentiles of the valid disparities that span the default colour range."""
COLOUR_MARGIN = 0.1
"""The default colour range's top is widened by this fraction of its span (nearer objects, later frames)."""


def colour_range(
    disparity: np.ndarray,
    valid: np.ndarray | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    margin: float = COLOUR_MARGIN,
) -> tuple[float, float]:
    """The colour range (px) of a disparity map: the one rule of every colour image las2 writes.

    From the valid disparities (finite, above 0 px, and inside ``valid`` when given): their 1st percentile at the
    bottom, their 99th percentile widened by ``margin`` × (99th − 1st) at the top, so that a few outliers (an SGBM
    speckle, a mismatch at the image border) do not squeeze the rest of the map into one colour. ``vmin`` /
    ``vmax``, when given, replace either end (fix them to colour several maps alike).

    Args:
        disparity: H×W disparity in pixels (NaN / inf / ≤ 0 are invalid).
        valid: optional H×W boolean mask of the pixels to take into account.
        vmin, vmax: fixed ends in pixels, or None for the rule above.
        margin: fraction of the percentile span added at the top.
    Returns:
        (low, high) in pixels with high > low.
    """
    lo = None if vmin is None else float(vmin)
    hi = None if vmax is None else float(vmax)
    if lo is None or hi is None:
        d = np.asarray(disparity, dtype=np.float64)
        keep = np.isfinite(d) & (d > 0)
        if valid is not None:
            keep &= np.asarray(valid, dtype=bool)
        values = d[keep]
        if values.size:
            p_lo, p_hi = (float(v) for v in np.percentile(values, COLOUR_PERCENTILES))
            p_hi += margin * (p_hi - p_lo)
        else:  # nothing valid: a 0..1 px range (the map is one colour either way)
            p_lo, p_hi = 0.0, 1.0
        if lo is None:
            lo = p_lo if hi is None else min(p_lo, hi - 1e-3)
        if hi is None:
            hi = p_hi
    return lo, max(hi, lo + 1e-3)


def describe_colour_ranges(ranges: list[tuple[float, float]], fixed: bool = False) -> str:
    """One line that says which colour range (px) the colour images of one run used, and how to keep it.

    ``ranges``: the (low, high) of each image, in order; ``fixed``: both ends came from ``--vmin/--vmax``.
    """
    lows, highs = [lo for lo, _ in ranges], [hi for _, hi in ranges]
    if fixed:
        return f"colours: {lows[0]:.1f}-{highs[0]:.1f} px (--vmin/--vmax)"
    if len(ranges) == 1:
        return (
            f"colours: {lows[0]:.1f}-{highs[0]:.1f} px (1st-99th percentile of the valid disparities + 10 %); "
            f"--vmin {lows[0]:.1f} --vmax {highs[0]:.1f} keeps this range for other runs"
        )
    return (
        f"colours: a range per pair (1st-99th percentile + 10 %), lows {min(lows):.1f}-{max(lows):.1f} px, "
        f"highs {min(highs):.1f}-{max(highs):.1f} px; --vmin {min(lows):.1f} --vmax {max(highs):.1f} "
        "gives every pair one range"
    )


def colorize(disparity: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """Disparity H×W (px) → turbo RGB uint8 H×W×3 (near = red, far = blue); non-finite pixels are black.

    The range is :func:`colour_range`'s (1st–99th percentile of the valid disparities, plus a margin at the top);
    ``vmin`` / ``vmax`` fix either end. Values outside the range get the end colours.
    """
    d = np.asarray(disparity, dtype=np.float64)
    finite = np.isfinite(d)
    lo, hi = colour_range(d, vmin=vmin, vmax=vmax)
    rgb = turbo((np.where(finite, d, lo) - lo) / (hi - lo))
    rgb[~finite] = 0
    return rgb


# Disparity: viridis-like ramp from near (bright) to far (dark) is the usual reading; we map low→dark.
_DISP_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_DISP_COLORS = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], float)

# Error: blue (well below the threshold) → yellow (at it) → dark red (4× the threshold and more).
_ERR_STOPS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0])
_ERR_COLORS = np.array(
    [(49, 54, 149), (69, 117, 180), (171, 217, 233), (254, 224, 144), (244, 109, 67), (165, 0, 38)], float
)


def _ramp(values: np.ndarray, stops: np.ndarray, colors: np.ndarray) -> np.ndarray:
    out = np.empty(values.shape + (3,), dtype=np.float64)
    for c in range(3):
        out[..., c] = np.interp(values, stops, colors[:, c])
    return out


def colorize_disparity(
    disp: np.ndarray, vmin: float | None = None, vmax: float | None = None, valid: np.ndarray | None = None
) -> np.ndarray:
    """Map an H×W disparity (px) to RGB on :func:`colour_range`'s range (1st–99th percentile of the
    valid disparities, or of those inside ``valid``, plus a margin); ``vmin`` / ``vmax`` fix either end.

    Non-finite pixels are black.
    """
    d = np.asarray(disp, dtype=np.float64)
    finite = np.isfinite(d)
    vmin, vmax = colour_range(d, valid, vmin, vmax)
    t = np.clip((np.where(finite, d, vmin) - vmin) / (vmax - vmin), 0.0, 1.0)
    rgb = _ramp(t, _DISP_STOPS, _DISP_COLORS)
    rgb[~finite] = 0
    return rgb.round().astype(np.uint8)


def colorize_error(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, threshold: float = 3.0) -> np.ndarray:
    """Map |pred − gt| on the scored pixels (``mask``) to RGB relative to ``threshold`` px; others are black."""
    err = np.abs(np.asarray(pred, np.float64) - np.asarray(gt, np.float64))
    m = np.asarray(mask, bool) & np.isfinite(err)
    ratio = np.where(m, err / max(threshold, 1e-6), 0.0)
    rgb = _ramp(np.clip(ratio, 0.0, _ERR_STOPS[-1]), _ERR_STOPS, _ERR_COLORS)
    rgb[~m] = 0
    return rgb.round().astype(np.uint8)
