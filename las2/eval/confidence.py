"""Confidence evaluation for ``las2 eval --confidence``: sparsification per image, summary, markdown and plot.

:class:`ConfidenceEvaluation` collects one :class:`las2.eval.sparsification.Sparsification` per evaluated image
(on the pixels the benchmark protocol scores) and summarises them as a mean over images: the mean curves, the
AUC of the confidence, of the oracle and of random removal, ``auc − oracle_auc`` and the mean confidence. The
JSON section it writes (``results.json`` → ``"confidence"``)::

    {"aggregation": "mean over images", "fractions": [...], "images": N,
     "conf_mean": ..., "auc": ..., "oracle_auc": ..., "random_auc": ..., "auc_excess": ...,
     "curve": [...], "oracle": [...], "random": [...],
     "per_image": [{"name": ..., "pixels": ..., "conf_mean": ..., "auc": ..., ..., "curve": [...], "oracle": [...]}]}
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError
from las2.eval.sparsification import DEFAULT_FRACTIONS, Sparsification, sparsification

SUMMARY_KEYS = ("conf_mean", "auc", "oracle_auc", "random_auc", "auc_excess")
LABELS = {
    "conf_mean": "mean conf.",
    "auc": "AUC",
    "oracle_auc": "oracle AUC",
    "random_auc": "random AUC",
    "auc_excess": "AUC − oracle",
}


def prediction_confidence(output: Any) -> np.ndarray | None:
    """The float32 H×W confidence of a matcher's ``predict`` output (``.confidence`` or a tuple's second item)."""
    if hasattr(output, "confidence"):
        conf = output.confidence
    elif isinstance(output, tuple | list) and len(output) > 1:
        conf = output[1]
    else:
        return None
    if conf is None:
        return None
    if hasattr(conf, "detach"):
        conf = conf.detach().cpu().numpy()
    conf = np.asarray(conf, dtype=np.float32)
    while conf.ndim > 2 and conf.shape[0] == 1:
        conf = conf[0]
    return conf


class ConfidenceEvaluation:
    """Accumulates the sparsification of each image; :meth:`summary` is the ``"confidence"`` JSON section."""

    def __init__(self, fractions: tuple[float, ...] = DEFAULT_FRACTIONS) -> None:
        self.fractions = fractions
        self.images: list[tuple[str, Sparsification]] = []

    def add(self, name: str, output: Any, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
        """Score one image's confidence; returns its scalar figures (for the per-image row).

        Raises :class:`las2.errors.InputError` when the output has no confidence or it has the wrong shape.
        """
        conf = prediction_confidence(output)
        if conf is None:
            raise InputError("--confidence needs a matcher that returns a confidence map; this one gives none")
        if conf.shape != pred.shape:
            raise InputError(f"confidence of shape {conf.shape} for {name}, expected {pred.shape}")
        result = sparsification(pred, gt, conf, mask, self.fractions)
        if result.pixels:
            self.images.append((name, result))
        return result.summary()

    def summary(self) -> dict[str, Any]:
        """Mean over the images with scored pixels of every figure and curve, plus the per-image curves."""
        doc: dict[str, Any] = {"aggregation": "mean over images", "fractions": list(self.fractions)}
        doc["images"] = len(self.images)
        results = [r for _, r in self.images]
        for key in SUMMARY_KEYS:
            values = [r.summary()[key] for r in results]
            doc[key] = float(np.mean(values)) if values else float("nan")
        for key in ("curve", "oracle", "random"):
            curves = (
                np.array([getattr(r, key) for r in results]) if results else np.full((1, len(self.fractions)), np.nan)
            )
            doc[key] = [float(v) for v in curves.mean(axis=0)]
        doc["per_image"] = [
            {"name": name, "pixels": r.pixels, **r.summary(), "curve": list(r.curve), "oracle": list(r.oracle)}
            for name, r in self.images
        ]
        return doc


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.3f}"


def confidence_markdown(result: dict[str, Any]) -> str:
    """Markdown table of an eval result's ``"confidence"`` section: one row per image and the mean ("" if none)."""
    section = result.get("confidence")
    if not section:
        return ""
    header = "| image | pixels | " + " | ".join(LABELS[k] for k in SUMMARY_KEYS) + " |"
    lines = [
        f"Confidence of {result['model']}: sparsification AUC (EPE in px over the removed fraction "
        f"{section['fractions'][0]:g}..{section['fractions'][-1]:g}; lower is better)",
        "",
        header,
        "|---|---:|" + "---:|" * len(SUMMARY_KEYS),
    ]
    for row in section["per_image"]:
        cells = [_fmt(row.get(k)) for k in SUMMARY_KEYS]
        lines.append(f"| {row['name']} | {row['pixels']} | " + " | ".join(cells) + " |")
    cells = [_fmt(section.get(k)) for k in SUMMARY_KEYS]
    lines.append(f"| mean of {section['images']} | | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def confidence_summary_line(result: dict[str, Any]) -> str | None:
    """One line with the mean figures of the ``"confidence"`` section (None if the result has none)."""
    s = result.get("confidence")
    if not s:
        return None
    return (
        f"  confidence ({s['images']} images, mean): AUC {_fmt(s['auc'])} (oracle {_fmt(s['oracle_auc'])}, random "
        f"{_fmt(s['random_auc'])}), AUC − oracle {_fmt(s['auc_excess'])}, mean confidence {_fmt(s['conf_mean'])}"
    )


def plot_sparsification(result: dict[str, Any], path: str | Path) -> Path:
    """Write the mean sparsification, oracle and random curves of an eval result as a PNG (needs matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("the sparsification plot needs matplotlib: pip install 'las2[report]'") from None
    s = result["confidence"]
    x = np.asarray(s["fractions"]) * 100.0
    fig, ax = plt.subplots(figsize=(5.5, 3.8), layout="constrained")
    ax.plot(x, s["curve"], "o-", ms=3, label=f"{result['model']} confidence (AUC {_fmt(s['auc'])})")
    ax.plot(x, s["oracle"], "k--", label=f"oracle (AUC {_fmt(s['oracle_auc'])})")
    ax.plot(x, s["random"], ":", color="grey", label=f"random (AUC {_fmt(s['random_auc'])})")
    ax.set_xlabel("pixels removed, least confident first (%)")
    ax.set_ylabel("EPE of the remaining pixels (px)")
    ax.set_title(f"{result['dataset']}: sparsification, mean of {s['images']} images", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    from las2.atomic import atomic_write

    path = Path(path)
    try:
        with atomic_write(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path


def write_sparsification_plot(result: dict[str, Any], path: str | Path) -> Path | None:
    """:func:`plot_sparsification` when matplotlib is installed; otherwise a ``las2: warning:`` line and None."""
    import importlib.util
    import sys

    if importlib.util.find_spec("matplotlib") is None:
        print(
            "las2: warning: matplotlib is not installed, so no sparsification.png (pip install 'las2[report]')",
            file=sys.stderr,
        )
        return None
    if not (result.get("confidence") or {}).get("images"):
        return None
    return plot_sparsification(result, path)
