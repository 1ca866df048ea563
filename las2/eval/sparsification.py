"""Sparsification curves: how well a confidence map ranks a disparity map's errors.

Remove the least confident scored pixels first and track the end-point error (EPE, px) of the pixels that
remain, against the fraction removed. A confidence that ranks errors well makes the curve fall fast. Two
reference curves come with it:

- **oracle**: remove the pixels with the largest error first (the best any confidence can do);
- **random**: remove pixels at random; in expectation the EPE of the rest stays the overall EPE (a flat curve).

The area under each curve (``auc``, trapezoid rule over the removed fraction, in px × fraction) summarises it;
``auc − oracle_auc`` (≥ 0, lower is better) is the part of the area that is due to the confidence's ranking,
and a useful confidence has ``auc`` clearly below ``random_auc``.

Ties in the confidence carry no ranking information: when a cut falls inside a group of equal confidences,
the removed part of the group is counted with the group's mean error (the expectation over the orders of the
group). So a constant confidence gives exactly the random curve. A NaN confidence ranks lowest.

All inputs are numpy arrays (or torch tensors) of one shape; errors and confidences may be any real numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from las2.errors import InputError
from las2.eval.metrics import _to_numpy

DEFAULT_FRACTIONS: tuple[float, ...] = tuple(float(f) for f in np.round(np.linspace(0.0, 0.95, 20), 6))
"""Removed fractions 0, 0.05, …, 0.95 (20 steps)."""


def _fractions(fractions: Sequence[float]) -> np.ndarray:
    f = np.asarray(fractions, dtype=np.float64)
    if f.ndim != 1 or f.size < 2 or not np.all(np.isfinite(f)) or f.min() < 0 or f.max() >= 1:
        raise InputError("sparsification fractions must be at least two values in [0, 1)")
    if np.any(np.diff(f) <= 0):
        raise InputError("sparsification fractions must increase")
    return f


def _removed_counts(n: int, fractions: np.ndarray) -> np.ndarray:
    return np.minimum(np.round(fractions * n).astype(np.int64), n - 1)


def _tail_sums(values: np.ndarray) -> np.ndarray:
    """tail[i] = Σ values[i:] for i = 0..n (tail[n] = 0); exact with infinite values (no inf − inf)."""
    return np.concatenate([np.cumsum(values[::-1])[::-1], [0.0]])


def sparsification_curve(error: Any, confidence: Any, fractions: Sequence[float] = DEFAULT_FRACTIONS) -> np.ndarray:
    """EPE (px) of the pixels left after removing the ``fractions`` least confident ones.

    Args:
        error: absolute disparity errors (px) of the scored pixels, any shape.
        confidence: their confidences, same shape (higher = more trusted); ties count with their mean error.
        fractions: increasing removed fractions in [0, 1).
    Returns:
        float64 array, one EPE per fraction (NaN everywhere when there is no pixel).
    """
    err = _to_numpy(error).astype(np.float64).ravel()
    conf = _to_numpy(confidence).astype(np.float64).ravel()
    if err.shape != conf.shape:
        raise InputError(f"error has {err.size} values but confidence has {conf.size}")
    f = _fractions(fractions)
    n = err.size
    if n == 0:
        return np.full(f.shape, np.nan)
    conf = np.where(np.isnan(conf), -np.inf, conf)
    order = np.argsort(conf, kind="stable")
    c, e = conf[order], err[order]
    k = _removed_counts(n, f)
    tail = _tail_sums(e)
    # The tie group [a, b) at the cut (the group of pixel k, the first one kept): the part of it that is kept
    # counts with the group's mean error.
    a = np.searchsorted(c, c[k], side="left")
    b = np.searchsorted(c, c[k], side="right")
    group_sum = (
        tail[a] - tail[b] if np.isfinite(tail[0]) else np.array([e[i:j].sum() for i, j in zip(a, b, strict=True)])
    )
    kept_in_group = (b - k) * (group_sum / (b - a))
    return (tail[b] + kept_in_group) / (n - k)


def oracle_curve(error: Any, fractions: Sequence[float] = DEFAULT_FRACTIONS) -> np.ndarray:
    """EPE (px) of the pixels left after removing the ``fractions`` with the largest errors (the lower bound)."""
    err = np.sort(_to_numpy(error).astype(np.float64).ravel())[::-1]
    f = _fractions(fractions)
    if err.size == 0:
        return np.full(f.shape, np.nan)
    k = _removed_counts(err.size, f)
    return _tail_sums(err)[k] / (err.size - k)


def random_curve(error: Any, fractions: Sequence[float] = DEFAULT_FRACTIONS) -> np.ndarray:
    """Expected EPE (px) after removing the ``fractions`` at random: the overall EPE at every fraction."""
    err = _to_numpy(error).astype(np.float64).ravel()
    f = _fractions(fractions)
    return np.full(f.shape, err.mean() if err.size else np.nan)


def curve_auc(values: Any, fractions: Sequence[float] = DEFAULT_FRACTIONS) -> float:
    """Area under a sparsification curve by the trapezoid rule over the removed fraction (px × fraction)."""
    v = np.asarray(values, dtype=np.float64)
    f = _fractions(fractions)
    if v.shape != f.shape:
        raise InputError(f"{v.size} curve values for {f.size} fractions")
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(f)))


@dataclass(frozen=True)
class Sparsification:
    """Sparsification of one image (or one set of pixels scored together).

    ``curve``, ``oracle`` and ``random`` are EPE values (px) at ``fractions`` removed; the ``*_auc`` are their
    areas (:func:`curve_auc`); ``mean_confidence`` is the mean confidence of the scored pixels.
    """

    fractions: tuple[float, ...]
    curve: tuple[float, ...]
    oracle: tuple[float, ...]
    random: tuple[float, ...]
    auc: float
    oracle_auc: float
    random_auc: float
    mean_confidence: float
    pixels: int

    @property
    def excess_auc(self) -> float:
        """``auc − oracle_auc`` (px × fraction, ≥ 0 up to rounding; lower is better)."""
        return self.auc - self.oracle_auc

    def summary(self) -> dict[str, float]:
        """The scalar figures: ``conf_mean``, ``auc``, ``oracle_auc``, ``random_auc``, ``auc_excess``."""
        return {
            "conf_mean": self.mean_confidence,
            "auc": self.auc,
            "oracle_auc": self.oracle_auc,
            "random_auc": self.random_auc,
            "auc_excess": self.excess_auc,
        }


def sparsification(
    pred: Any,
    gt: Any,
    confidence: Any,
    valid: Any | None = None,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
) -> Sparsification:
    """Sparsification, oracle and random curves of a disparity map and its confidence.

    Args:
        pred: predicted disparity (px), H×W (or any shape).
        gt: ground-truth disparity (px), same shape.
        confidence: confidence, same shape (higher = more trusted).
        valid: boolean mask of the scored pixels; default finite, positive ground truth.
        fractions: removed fractions (default 0, 0.05, …, 0.95).
    Returns:
        :class:`Sparsification` over the scored pixels (non-finite predictions count as infinite errors).
    """
    p = _to_numpy(pred).astype(np.float64)
    g = _to_numpy(gt).astype(np.float64)
    c = _to_numpy(confidence).astype(np.float64)
    p, g, c = (np.squeeze(x) if x.shape != g.shape or x.ndim > 2 else x for x in (p, g, c))
    g = np.squeeze(g)
    if p.shape != g.shape or c.shape != g.shape:
        raise InputError(f"shapes differ: prediction {p.shape}, ground truth {g.shape}, confidence {c.shape}")
    mask = np.isfinite(g) & (g > 0) if valid is None else np.squeeze(_to_numpy(valid)).astype(bool) & np.isfinite(g)
    if mask.shape != g.shape:
        raise InputError(f"mask shape {mask.shape} differs from ground-truth shape {g.shape}")
    err = np.abs(p[mask] - g[mask])
    err[~np.isfinite(err)] = np.inf
    conf = c[mask]
    f = _fractions(fractions)
    curve = sparsification_curve(err, conf, f)
    oracle = oracle_curve(err, f)
    rand = random_curve(err, f)
    return Sparsification(
        fractions=tuple(float(x) for x in f),
        curve=tuple(float(x) for x in curve),
        oracle=tuple(float(x) for x in oracle),
        random=tuple(float(x) for x in rand),
        auc=curve_auc(curve, f) if err.size else float("nan"),
        oracle_auc=curve_auc(oracle, f) if err.size else float("nan"),
        random_auc=curve_auc(rand, f) if err.size else float("nan"),
        mean_confidence=float(np.nanmean(conf)) if conf.size else float("nan"),
        pixels=int(err.size),
    )
