"""Classical baseline: OpenCV semi-global block matching (StereoSGBM) behind the matcher API.

Needs the optional dependency ``opencv-python-headless`` (extra ``las2[sgbm]``).

``SGBMMatcher.predict(left, right)`` returns a :class:`StereoPrediction` (a named tuple, so
``disp, conf = matcher.predict(l, r)`` works too):

- ``disparity``: float32 H×W, left-view disparity in pixels, dense. OpenCV leaves the first
  ``min_disp + num_disp`` columns unmatched; by default (``pad_border``) both images are first extended to
  the left by replicating their first column, so that the border is matched too. Pixels SGBM marks invalid
  (uniqueness or speckle filter) and, with ``lr_check``, pixels that fail the left-right check are **filled**
  per scanline with the smaller of the nearest valid disparities to their left and right (occlusions
  belong to the background, which has the smaller disparity). A row with no valid pixel gets the median of
  all valid pixels (``min_disp`` if there is none).
- ``confidence``: float32 H×W in [0, 1]. With ``lr_check`` (default) the right-view disparity is computed
  too (by matching the mirrored pair, right view as reference) and a pixel is checked against
  d_R(x − d_L(x)): it fails when the two differ by more than ``lr_tol`` px; a passing pixel gets
  ``1 − |d_L − d_R| / (2·lr_tol)``, in [0.5, 1]. A valid pixel whose match has no right-view disparity (or
  falls outside the right image) cannot be checked: it is kept with confidence 0.5. Filled pixels get 0.
  Without ``lr_check``, valid pixels get 1 and filled pixels 0.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from las2.errors import InputError
from las2.inference.prediction import StereoPrediction
from las2.inference.protocol import PairPipeline

_MODES = {
    "sgbm": "STEREO_SGBM_MODE_SGBM",
    "hh": "STEREO_SGBM_MODE_HH",
    "3way": "STEREO_SGBM_MODE_SGBM_3WAY",
    "hh4": "STEREO_SGBM_MODE_HH4",
}


UNCHECKED_CONFIDENCE = 0.5  # valid pixels whose match in the right view has no disparity to compare with


def _cv2() -> Any:
    try:
        import cv2
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError("--model sgbm needs OpenCV: pip install 'las2[sgbm]' (opencv-python-headless)") from None
    return cv2


def _as_uint8_image(img: Any, name: str) -> np.ndarray:
    if hasattr(img, "detach"):  # torch tensor, C×H×W or 1×C×H×W in 0..255
        img = img.detach().cpu().numpy()
        img = np.squeeze(img, 0) if img.ndim == 4 else img
        img = np.moveaxis(img, 0, -1) if img.ndim == 3 and img.shape[0] in (1, 3) else img
    elif not isinstance(img, np.ndarray):  # PIL image
        img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise InputError(f"{name} image must be H×W or H×W×3, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = np.clip(np.round(img.astype(np.float64)), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def fill_invalid(disp: np.ndarray, valid: np.ndarray, default: float = 0.0) -> np.ndarray:
    """Fill invalid pixels of an H×W disparity row by row with min(nearest valid left, nearest valid right).

    Pixels with a valid neighbour on one side only take that one; rows without any valid pixel take the
    median of all valid pixels (``default`` if the image has none).
    """
    d = np.asarray(disp, dtype=np.float32)
    valid = np.asarray(valid, dtype=bool)
    if valid.all():
        return d.copy()
    h, w = d.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    # Index of the nearest valid pixel at or before (left) / at or after (right) each pixel; -1 / w if none.
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    big = np.float32(np.inf)
    left_val = np.where(left_idx >= 0, d[rows, np.clip(left_idx, 0, w - 1)], big)
    right_val = np.where(right_idx < w, d[rows, np.clip(right_idx, 0, w - 1)], big)
    filled = np.minimum(left_val, right_val)
    fallback = float(np.median(d[valid])) if valid.any() else float(default)
    filled = np.where(np.isfinite(filled), filled, np.float32(fallback))
    return np.where(valid, d, filled).astype(np.float32)


class SGBMMatcher(PairPipeline):
    """OpenCV StereoSGBM with the matcher API: ``predict(left, right) -> StereoPrediction``
    (:class:`las2.inference.protocol.PairPipeline`: ``scale`` / ``max_disp`` run it on a resized pair).

    Args:
        max_disp: largest disparity searched (px) when ``num_disp`` is not given; the search covers
            ``[min_disp, min_disp + num_disp)``, ``num_disp`` = ``max_disp − min_disp`` rounded up to 16.
        min_disp: smallest disparity searched (px, integer).
        num_disp: number of disparities searched (multiple of 16), overrides ``max_disp``.
        block_size: odd matching block size (px).
        p1, p2: smoothness penalties; default 8·C·block² and 32·C·block² (C = image channels).
        uniqueness: uniqueness ratio (%) of OpenCV; speckle_window / speckle_range: speckle filter.
        pre_filter_cap: OpenCV pre-filter clip value. mode: ``"sgbm"`` (5 paths), ``"hh"`` (8 paths),
            ``"3way"`` (fast, default) or ``"hh4"``.
        lr_check / lr_tol: left-right consistency check and its tolerance (px).
        pad_border: extend the images to the left before matching so that the left border (which OpenCV
            leaves unmatched) gets disparities too (see :meth:`_raw`).
        threads: OpenCV worker threads (``cv2.setNumThreads``, process-wide); None leaves OpenCV's setting.
    """

    name = "sgbm"
    model_name = "sgbm"
    device = "cpu"
    precision = "fp32"
    model = None  # no network

    def __init__(
        self,
        max_disp: int = 192,
        *,
        min_disp: int = 0,
        num_disp: int | None = None,
        block_size: int = 5,
        p1: int | None = None,
        p2: int | None = None,
        uniqueness: int = 10,
        speckle_window: int = 100,
        speckle_range: int = 2,
        pre_filter_cap: int = 63,
        mode: str = "3way",
        lr_check: bool = True,
        lr_tol: float = 1.0,
        pad_border: bool = True,
        threads: int | None = None,
    ) -> None:
        if num_disp is None:
            span = int(math.ceil(max_disp - min_disp))
            if span <= 0:
                raise InputError(f"max_disp ({max_disp}) must exceed min_disp ({min_disp})")
            num_disp = 16 * math.ceil(span / 16)
        if num_disp <= 0 or num_disp % 16:
            raise InputError(f"num_disp must be a positive multiple of 16, got {num_disp}")
        if block_size < 1 or block_size % 2 == 0:
            raise InputError(f"block_size must be odd and positive, got {block_size}")
        if mode not in _MODES:
            raise InputError(f"unknown SGBM mode {mode!r}; choose one of {sorted(_MODES)}")
        self.min_disp = int(min_disp)
        self.num_disp = int(num_disp)
        self.block_size = int(block_size)
        self.p1, self.p2 = p1, p2
        self.uniqueness = int(uniqueness)
        self.speckle_window = int(speckle_window)
        self.speckle_range = int(speckle_range)
        self.pre_filter_cap = int(pre_filter_cap)
        self.mode = mode
        self.lr_check = bool(lr_check)
        self.lr_tol = float(lr_tol)
        self.pad_border = bool(pad_border)
        self._cv = _cv2()
        if threads:  # OpenCV's thread pool is process-wide
            self._cv.setNumThreads(int(threads))
        self._matchers: dict[int, Any] = {}
        self._lock = threading.Lock()  # one OpenCV matcher object: calls are serialised

    @property
    def weights_description(self) -> str:
        """What stands where a network's weights would (for the commands' summaries)."""
        return f"none (classical OpenCV StereoSGBM: {self!r})"

    @classmethod
    def for_range(cls, d_min: float, d_max: float, **kwargs: Any) -> SGBMMatcher:
        """A matcher searching exactly the (ground-truth) disparity range [d_min, d_max] px, widened to 16s."""
        if not (math.isfinite(d_min) and math.isfinite(d_max)) or d_max < d_min:
            raise InputError(f"invalid disparity range [{d_min}, {d_max}]")
        lo = int(math.floor(d_min))
        num = 16 * math.ceil((int(math.ceil(d_max)) - lo + 1) / 16)
        return cls(min_disp=lo, num_disp=num, **kwargs)

    @property
    def max_disp(self) -> int:
        """Largest disparity the search can return (px)."""
        return self.min_disp + self.num_disp - 1

    def _matcher(self, channels: int) -> Any:
        if channels not in self._matchers:
            cv = self._cv
            area = channels * self.block_size**2
            self._matchers[channels] = cv.StereoSGBM_create(
                minDisparity=self.min_disp,
                numDisparities=self.num_disp,
                blockSize=self.block_size,
                P1=self.p1 if self.p1 is not None else 8 * area,
                P2=self.p2 if self.p2 is not None else 32 * area,
                disp12MaxDiff=-1,  # our own left-right check below
                preFilterCap=self.pre_filter_cap,
                uniquenessRatio=self.uniqueness,
                speckleWindowSize=self.speckle_window,
                speckleRange=self.speckle_range,
                mode=getattr(cv, _MODES[self.mode]),
            )
        return self._matchers[channels]

    def _raw(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SGBM disparity (float32 px) and its validity mask for the left view.

        OpenCV leaves the first ``min_disp + num_disp`` columns unmatched; with ``pad_border`` both images are
        extended to the left by that many replicated columns first, so those columns get a disparity too.
        """
        channels = 1 if left.ndim == 2 else left.shape[2]
        pad = max(self.min_disp + self.num_disp, 0) if self.pad_border else 0
        if pad:
            widths = ((0, 0), (pad, 0)) + (((0, 0),) if left.ndim == 3 else ())
            left = np.pad(left, widths, mode="edge")
            right = np.pad(right, widths, mode="edge")
        fixed = self._matcher(channels).compute(left, right)[:, pad:]  # int16, 4 fractional bits
        valid = fixed >= self.min_disp * 16
        return fixed.astype(np.float32) / 16.0, valid

    @property
    def max_disparity(self) -> float:
        """The largest disparity (px) the search covers (:attr:`max_disp`)."""
        return float(self.max_disp)

    def read_image(self, image: Any) -> np.ndarray:
        """One view as uint8 H×W×3 RGB or H×W gray (PIL, numpy or tensors in 0..255; grey stays grey)."""
        return _as_uint8_image(image, "image")

    def run_pairs(self, pairs: list[tuple[np.ndarray, np.ndarray]], confidence: bool) -> list[StereoPrediction]:
        """Match each decoded pair (see :meth:`match`)."""
        with self._lock:
            return [self.match(left, right) for left, right in pairs]

    def match(self, left: Any, right: Any) -> StereoPrediction:
        """Match one rectified pair at its own resolution (uint8 H×W×3 RGB or H×W gray; PIL, numpy or tensors
        in 0..255): disparity float32 H×W px, holes filled; confidence float32 H×W in [0, 1]."""
        left = _as_uint8_image(left, "left")
        right = _as_uint8_image(right, "right")
        if left.shape != right.shape:
            raise InputError(f"left and right images differ in size: {left.shape} vs {right.shape}")
        disp, valid = self._raw(left, right)
        h, w = disp.shape
        if self.lr_check:
            disp_r, valid_r = self._raw(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]))
            disp_r, valid_r = disp_r[:, ::-1], valid_r[:, ::-1]
            xr = np.round(np.arange(w)[None, :] - disp).astype(np.int64)
            inside = (xr >= 0) & (xr < w)
            rows = np.arange(h)[:, None]
            xr_c = np.clip(xr, 0, w - 1)
            diff = np.abs(disp - disp_r[rows, xr_c])
            checked = valid & inside & valid_r[rows, xr_c]
            valid = valid & ~(checked & (diff > self.lr_tol))
            conf = np.where(checked, np.clip(1.0 - diff / (2.0 * self.lr_tol), 0.0, 1.0), UNCHECKED_CONFIDENCE)
            conf = np.where(valid, conf, 0.0)
        else:
            conf = valid.astype(np.float64)
        filled = fill_invalid(disp, valid, default=float(self.min_disp))
        return StereoPrediction(filled.astype(np.float32), conf.astype(np.float32))

    def __repr__(self) -> str:
        return (
            f"SGBMMatcher(min_disp={self.min_disp}, num_disp={self.num_disp}, block_size={self.block_size}, "
            f"mode={self.mode!r}, lr_check={self.lr_check})"
        )
