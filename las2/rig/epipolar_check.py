"""How far a rectified pair is from horizontal epipolar lines: :func:`vertical_offset` over refined feature matches."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from las2.rig.calibration import require_cv2
from las2.rig.rectifier import _as_image

MAX_VERTICAL_OFFSET = 1.0  # px; above this the rectified pair is not trusted (warning)


@dataclass(frozen=True)
class VerticalOffset:
    """Median |y_right − y_left| (pixels) over ``matches`` refined feature matches (NaN when fewer than 10), and
    the median of the signed y_right − y_left (a constant shift of the right view shows here with its sign)."""

    median: float
    matches: int
    signed: float = float("nan")

    def problem(self, what: str) -> str | None:
        """Why ``what`` (a rectified pair) is not to be trusted — not measured, or more than
        :data:`MAX_VERTICAL_OFFSET` px of vertical offset — as one sentence; None when it is fine."""
        if not math.isfinite(self.median):
            return f"{what}: vertical offset after rectifying could not be measured ({self.matches} feature matches)"
        if self.median > MAX_VERTICAL_OFFSET:
            return (
                f"{what}: the rectified pair still has {self.median:.2f} px median vertical offset "
                f"(> {MAX_VERTICAL_OFFSET:g} px): the calibration does not fit these images (wrong file, cameras "
                "moved, or LEFT/RIGHT swapped)"
            )
        return None

    def __str__(self) -> str:
        if not math.isfinite(self.median):
            return f"not measured ({self.matches} feature matches, need 10)"
        return f"{self.median:.2f} px median over {self.matches} feature matches"


def _gray_uint8(cv2: Any, image: Any) -> np.ndarray:
    a = _as_image(image)
    if a.dtype != np.uint8:
        a = np.clip(a.astype(np.float32) * (255.0 / 65535.0 if a.dtype == np.uint16 else 1.0), 0, 255)
        a = (a + 0.5).astype(np.uint8)
    if a.ndim == 3 and a.shape[2] >= 3:
        return cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2GRAY)
    return a.reshape(a.shape[0], a.shape[1])


def _refine_translation(
    cv2: Any, template: np.ndarray, image: np.ndarray, centre: tuple[float, float], iterations: int = 12
) -> tuple[float, float] | None:
    """Sub-pixel position in ``image`` of ``template`` (odd square, float32), starting at ``centre`` (x, y).

    Inverse-compositional Lucas–Kanade for a translation, with the patch normalised to the template's mean and
    contrast at each step (the two cameras expose differently). None when it does not converge.
    """
    size = template.shape[1], template.shape[0]
    t = template - template.mean()
    gy, gx = np.gradient(t)
    hessian = np.array([[np.sum(gx * gx), np.sum(gx * gy)], [np.sum(gx * gy), np.sum(gy * gy)]])
    if np.linalg.cond(hessian) > 1e4:  # an edge: the position along it is not determined
        return None
    inverse = np.linalg.inv(hessian)
    x, y = centre
    t_std = float(t.std())
    for _ in range(iterations):
        patch = cv2.getRectSubPix(image, size, (float(x), float(y))).astype(np.float64)
        patch -= patch.mean()
        p_std = float(patch.std())
        if p_std < 1e-6:
            return None
        error = patch * (t_std / p_std) - t
        dx, dy = inverse @ np.array([np.sum(gx * error), np.sum(gy * error)])
        x, y = x - dx, y - dy
        if abs(x - centre[0]) > 3 or abs(y - centre[1]) > 3:
            return None
        if dx * dx + dy * dy < 1e-6:
            return x, y
    return x, y


def vertical_offset(
    left: Any,
    right: Any,
    max_features: int = 2000,
    ratio: float = 0.75,
    max_matches: int = 300,
    patch: int = 7,
    search: int = 3,
    min_score: float = 0.8,
) -> VerticalOffset:
    """Measure the vertical disparity left in a (supposedly rectified) pair, with sub-pixel precision.

    ORB features are matched left → right (Hamming distance, Lowe's ratio test at ``ratio``). ORB positions are
    whole pixels of their pyramid level, so each match is then refined: the (2·patch+1)² left patch around the
    feature is located in the right image by normalised cross-correlation within ±``search`` px of the match, then
    to sub-pixel precision by Lucas–Kanade (translation). Matches with a weak correlation (< ``min_score``), on a
    straight edge, or that do not converge are dropped; the ``max_matches`` most distinctive matches (smallest
    descriptor distance) are refined. The result is the median |y_right − y_left| over the refined matches, robust
    to the few wrong matches left. A well-rectified pair gives about 0.1–0.3 px; above 1 px a stereo network loses
    accuracy.

    Args:
        left, right: images (H×W or H×W×3, any dtype accepted by :meth:`StereoRectifier.rectify`, or paths).
    """
    cv2 = require_cv2()
    gl, gr = _gray_uint8(cv2, left), _gray_uint8(cv2, right)
    orb = cv2.ORB_create(nfeatures=max_features)
    kl, dl = orb.detectAndCompute(gl, None)
    kr, dr = orb.detectAndCompute(gr, None)
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return VerticalOffset(float("nan"), 0)
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(dl, dr, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    good = sorted(good, key=lambda m: m.distance)[:max_matches]
    h, w = gl.shape
    reach = patch + search
    fl, fr = gl.astype(np.float32), gr.astype(np.float32)
    dys = []
    for m in good:
        xl, yl = (int(round(c)) for c in kl[m.queryIdx].pt)
        xr, yr = (int(round(c)) for c in kr[m.trainIdx].pt)
        if min(xl, yl, xr, yr) < reach or max(xl, xr) >= w - reach or max(yl, yr) >= h - reach:
            continue
        template = fl[yl - patch : yl + patch + 1, xl - patch : xl + patch + 1]
        if float(template.std()) < 2.0:  # flat patch: no reliable peak
            continue
        window = fr[yr - reach : yr + reach + 1, xr - reach : xr + reach + 1]
        scores = cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED)
        iy, ix = np.unravel_index(int(np.argmax(scores)), scores.shape)
        if float(scores[iy, ix]) < min_score:
            continue
        found = _refine_translation(cv2, template, fr, (float(xr + ix - search), float(yr + iy - search)))
        if found is not None:
            dys.append(found[1] - yl)
    if len(dys) < 10:
        return VerticalOffset(float("nan"), len(dys))
    dy = np.asarray(dys)
    return VerticalOffset(float(np.median(np.abs(dy))), len(dys), float(np.median(dy)))
