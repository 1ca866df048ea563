"""The evaluation loop: run a matcher over benchmark samples and aggregate the errors by the protocol.

A *matcher* is any object with ``predict(left, right)`` (or ``predict_sample(sample)``, which also sees the ground
truth, for oracle baselines such as :class:`las2.eval.matchers.GroundTruthRangeSGBM`) taking uint8 H×W×3 RGB numpy
images and returning either an object with a ``.disparity`` attribute (float32 H×W, pixels; e.g.
``las2.StereoMatcher``'s result or :class:`las2.StereoPrediction`), a ``(disparity, confidence)`` tuple,
or the disparity array.
Samples are dicts of the data contract (``left``, ``right``, ``disparity``, ``valid``, ``nonocc``, ``meta``).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import DatasetError, InputError
from las2.eval.metrics import BAND_THRESHOLD_PX, ImageStats, discontinuity_band, image_stats
from las2.eval.protocol import IMAGE_MEAN, POOLED, Protocol


def scoring_mask(sample: dict[str, Any], protocol: Protocol) -> tuple[np.ndarray, bool]:
    """Boolean H×W mask of the pixels the protocol scores, and whether a needed non-occlusion mask was absent.

    Scored: ``valid`` (or finite, positive GT when the sample has no ``valid``) and finite
    0 < d_gt < ``protocol.max_disp``, and, for protocols that use it, ``nonocc``. A sample without a
    non-occlusion mask is scored on all its valid pixels, and the second return value says so.
    """
    gt = np.asarray(sample["disparity"], dtype=np.float32)
    valid = sample.get("valid")
    mask = np.isfinite(gt) & (gt > 0) & (gt < protocol.max_disp)
    if valid is not None:
        mask &= np.asarray(valid, dtype=bool)
    nonocc_missing = False
    if protocol.use_nonocc:
        nonocc = sample.get("nonocc")
        if nonocc is None:
            nonocc_missing = True
        else:
            mask &= np.asarray(nonocc, dtype=bool)
    return mask, nonocc_missing


def prediction_disparity(output: Any) -> np.ndarray:
    """The float32 disparity (px) from a matcher's ``predict`` output (object, tuple or array)."""
    if hasattr(output, "disparity"):
        disp = output.disparity
    elif isinstance(output, tuple | list):
        disp = output[0]
    else:
        disp = output
    if hasattr(disp, "detach"):
        disp = disp.detach().cpu().numpy()
    disp = np.asarray(disp, dtype=np.float32)
    while disp.ndim > 2 and disp.shape[0] == 1:  # 1×H×W or 1×1×H×W
        disp = disp[0]
    return disp


def sample_name(sample: dict[str, Any], index: int) -> str:
    """A readable name of the sample (``meta["name"]``, else dataset/scene, else the index)."""
    meta = sample.get("meta") or {}
    name = meta.get("name") or meta.get("scene") or f"{index:06d}"
    return str(name)


def _safe_filename(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "sample"


@dataclass
class EvalResult:
    """Outcome of one evaluation: per-image rows, counts and aggregated metrics.

    ``metrics`` uses the protocol's aggregation for each metric; ``pooled`` and ``image_mean`` give every
    metric under both aggregations; ``groups`` holds the same three dicts per group (DrivingStereo weather).
    """

    protocol: Protocol
    model: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    pooled: dict[str, float] = field(default_factory=dict)
    image_mean: dict[str, float] = field(default_factory=dict)
    groups: dict[str, dict[str, Any]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    confidence: dict[str, Any] | None = None  # sparsification summary (las2.eval.confidence), if evaluated

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN written as null)."""
        p = self.protocol
        extra = {} if self.confidence is None else {"confidence": self.confidence}
        return _json_clean(
            {
                "kind": "eval",
                "model": self.model,
                "dataset": p.name,
                "title": p.title,
                "protocol": {
                    "metrics": list(p.metrics),
                    "headline": p.headline,
                    "aggregation": {m: p.aggregation[m] for m in p.metrics},
                    "max_disp": p.max_disp,
                    "non_occluded_only": p.use_nonocc,
                    "group_by": p.group_by,
                },
                "metrics": self.metrics,
                "pooled": self.pooled,
                "image_mean": self.image_mean,
                "groups": self.groups,
                "counts": self.counts,
                "failures": self.failures,
                "info": self.info,
                "per_image": self.rows,
                **extra,
            }
        )


def _json_clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _json_clean(obj.item())
    return obj


def _metric_value(stats: ImageStats, key: str) -> float:
    if key == "epe":
        return stats.epe
    if key == "d1":
        return stats.d1
    if key.startswith("bad"):
        return stats.bad(float(key[3:]))
    raise KeyError(key)


def metric_keys(protocol: Protocol) -> list[str]:
    """All metric keys written for a protocol: its own, then the other bad-X thresholds and D1."""
    keys = list(protocol.metrics)
    for extra in [f"bad{t:.1f}" for t in protocol.thresholds] + ["d1", "epe"]:
        if extra not in keys:
            keys.append(extra)
    return keys


BAND_KEYS = (f"band_bad{BAND_THRESHOLD_PX:.1f}", "band_epe")
"""Boundary-band metric keys: Bad 2.0 and EPE on the scored pixels within ``BAND_RADIUS_PX`` of a depth jump."""


def _band_value(stats: ImageStats, key: str) -> float:
    return _metric_value(stats, key.removeprefix("band_"))


def aggregate(
    stats: Sequence[ImageStats], protocol: Protocol, band: Sequence[ImageStats] | None = None
) -> dict[str, dict[str, float]]:
    """Aggregate per-image statistics: ``{"metrics", "pooled", "image_mean"}``, each ``{metric: value}``.

    Pooled: over the pixels of all images together. Image mean: unweighted mean over images that have at
    least one scored pixel. ``metrics`` picks, per metric, the protocol's aggregation (pooled for metrics
    the protocol does not name). ``band``: per-image statistics of the boundary band
    (:func:`las2.eval.metrics.discontinuity_band`); its keys (``BAND_KEYS``) are averaged over the images
    that have a band, in ``metrics`` as in ``image_mean``, and left out where no image has one.
    """
    scored = [s for s in stats if s.n > 0]
    thresholds = protocol.thresholds
    total = ImageStats(
        n=sum(s.n for s in scored),
        abs_err_sum=sum(s.abs_err_sum for s in scored),
        bad_counts={t: sum(s.bad_counts[t] for s in scored) for t in thresholds},
        d1_count=sum(s.d1_count for s in scored),
    )
    pooled, image_mean, chosen = {}, {}, {}
    for key in metric_keys(protocol):
        pooled[key] = _metric_value(total, key)
        values = [_metric_value(s, key) for s in scored]
        image_mean[key] = float(np.mean(values)) if values else float("nan")
        how = protocol.aggregation.get(key, POOLED)
        chosen[key] = image_mean[key] if how == IMAGE_MEAN else pooled[key]
    in_band = [s for s in band or () if s.n > 0]
    if in_band:
        band_total = ImageStats(
            n=sum(s.n for s in in_band),
            abs_err_sum=sum(s.abs_err_sum for s in in_band),
            bad_counts={BAND_THRESHOLD_PX: sum(s.bad_counts[BAND_THRESHOLD_PX] for s in in_band)},
            d1_count=sum(s.d1_count for s in in_band),
        )
        for key in BAND_KEYS:
            pooled[key] = _band_value(band_total, key)
            values = [_band_value(s, key) for s in in_band]
            image_mean[key] = chosen[key] = float(np.mean(values)) if values else float("nan")
    return {"metrics": chosen, "pooled": pooled, "image_mean": image_mean}


def _iter_samples(dataset: Any, failures: list[str]) -> Iterator[tuple[int, dict[str, Any] | None]]:
    """Yield (index, sample) pairs; a sample that fails to load with :class:`DatasetError` yields None."""
    if hasattr(dataset, "__len__") and hasattr(dataset, "__getitem__"):
        for i in range(len(dataset)):
            try:
                yield i, dataset[i]
            except DatasetError as exc:
                failures.append(f"sample {i}: {exc}")
                yield i, None
    else:
        yield from enumerate(dataset)


def evaluate(
    matcher: Any,
    dataset: Iterable[dict[str, Any]],
    protocol: Protocol,
    *,
    model_name: str = "model",
    progress: bool = True,
    save_images_to: str | Path | None = None,
    limit: int | None = None,
    on_image: Callable[[dict[str, Any]], None] | None = None,
    confidence: bool = False,
) -> EvalResult:
    """Evaluate ``matcher`` on ``dataset`` (sized/indexable or any iterable of sample dicts) under ``protocol``.

    Samples without ground truth are skipped and counted (``no_ground_truth``), as are samples that fail
    to load (``failed``, with messages in ``failures``) and samples with no scored pixel (``no_scored_pixels``).
    ``save_images_to``: folder for colour-coded disparity and error-map PNGs per image. ``limit``: stop after
    that many evaluated images. ``on_image`` is called with each per-image row (e.g. to log it).
    ``confidence``: also score the matcher's confidence map by sparsification on the scored pixels
    (:mod:`las2.eval.confidence`; per-image figures in the rows, the summary in ``result.confidence``).
    """
    from tqdm.auto import tqdm

    result = EvalResult(protocol=protocol, model=model_name)
    counts = {"listed": 0, "evaluated": 0, "no_ground_truth": 0, "no_scored_pixels": 0, "failed": 0}
    counts["nonocc_mask_missing"] = 0
    stats_by_group: dict[str, list[ImageStats]] = {}
    all_stats: list[ImageStats] = []
    band_by_group: dict[str, list[ImageStats]] = {}
    all_band: list[ImageStats] = []
    total = len(dataset) if hasattr(dataset, "__len__") else None
    if limit is not None and total is not None:
        total = min(total, limit)
    image_dir = Path(save_images_to) if save_images_to is not None else None
    bar = tqdm(total=total, desc=f"{model_name} on {protocol.name}", unit="img", disable=not progress)
    keys = metric_keys(protocol)
    confidence_eval = None
    if confidence:
        from las2.eval.confidence import ConfidenceEvaluation

        confidence_eval = ConfidenceEvaluation()
    try:
        for index, sample in _iter_samples(dataset, result.failures):
            counts["listed"] += 1
            bar.update(1)
            if sample is None:
                counts["failed"] += 1
                continue
            if sample.get("disparity") is None:
                counts["no_ground_truth"] += 1
                continue
            name = sample_name(sample, index)
            mask, nonocc_missing = scoring_mask(sample, protocol)
            counts["nonocc_mask_missing"] += int(nonocc_missing)
            t0 = time.perf_counter()
            if hasattr(matcher, "predict_sample"):  # oracle matchers that read the ground truth (SGBM's range)
                output = matcher.predict_sample(sample)
            else:
                output = matcher.predict(sample["left"], sample["right"])
            elapsed_ms = 1000.0 * (time.perf_counter() - t0)
            pred = prediction_disparity(output)
            gt = np.asarray(sample["disparity"], dtype=np.float32)
            if pred.shape != gt.shape:
                raise InputError(
                    f"{model_name} returned a disparity of shape {pred.shape} for {name}, expected {gt.shape}"
                )
            stats = image_stats(pred, gt, mask, protocol.thresholds)
            band = image_stats(pred, gt, mask & discontinuity_band(gt, mask), (BAND_THRESHOLD_PX,))
            if stats.n == 0:
                counts["no_scored_pixels"] += 1
            counts["evaluated"] += 1
            group = _group_of(sample, protocol)
            row: dict[str, Any] = {"index": index, "name": name}
            if protocol.group_by:
                row[protocol.group_by] = group
            row.update({"height": int(gt.shape[0]), "width": int(gt.shape[1]), "scored_pixels": stats.n})
            row.update({k: _metric_value(stats, k) for k in keys})
            row["band_pixels"] = band.n
            row.update({k: _band_value(band, k) for k in BAND_KEYS})
            if confidence_eval is not None:
                row.update(confidence_eval.add(name, output, pred, gt, mask))
            row["predict_ms"] = elapsed_ms
            result.rows.append(row)
            all_stats.append(stats)
            all_band.append(band)
            if group is not None:
                stats_by_group.setdefault(group, []).append(stats)
                band_by_group.setdefault(group, []).append(band)
            if image_dir is not None:
                _save_images(image_dir, _safe_filename(f"{index:04d}_{name}"), pred, gt, mask, protocol)
            if on_image is not None:
                on_image(row)
            bar.set_postfix({protocol.headline: f"{row[protocol.headline]:.2f}"})
            if limit is not None and counts["evaluated"] >= limit:
                break
    finally:
        bar.close()
    agg = aggregate(all_stats, protocol, all_band)
    result.metrics, result.pooled, result.image_mean = agg["metrics"], agg["pooled"], agg["image_mean"]
    for group, group_stats in sorted(stats_by_group.items()):
        group_band = band_by_group[group]
        result.groups[group] = {"images": len(group_stats), **aggregate(group_stats, protocol, group_band)}
    incomplete = getattr(dataset, "incomplete", None)  # pairs the dataset left out for a missing file
    if incomplete is not None:
        counts["incomplete_pairs_skipped"] = len(incomplete)
    result.counts = counts
    if confidence_eval is not None:
        result.confidence = confidence_eval.summary()
    return result


def _group_of(sample: dict[str, Any], protocol: Protocol) -> str | None:
    if not protocol.group_by:
        return None
    meta = sample.get("meta") or {}
    value = meta.get(protocol.group_by)
    if value is None:  # DrivingStereo weather samples carry the weather as their scene
        value = meta.get("scene") or None
    return str(value) if value is not None else "unknown"


def _save_images(
    folder: Path, stem: str, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, protocol: Protocol
) -> None:
    from PIL import Image

    from las2.eval.visualize import colorize_disparity, colorize_error

    folder.mkdir(parents=True, exist_ok=True)
    from las2.eval.visualize import colour_range

    vmin, vmax = colour_range(gt, mask) if mask.any() else colour_range(pred)  # the ground truth's range
    threshold = float(protocol.headline[3:]) if protocol.headline.startswith("bad") else 3.0
    Image.fromarray(colorize_disparity(pred, vmin, vmax)).save(folder / f"{stem}_disp.png")
    Image.fromarray(colorize_error(pred, gt, mask, threshold=threshold)).save(folder / f"{stem}_error.png")
