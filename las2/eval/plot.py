"""Accuracy against latency (like the paper's Fig. 1) from ``las2 eval`` and ``las2 bench`` JSON files.

Needs matplotlib (extra ``las2[report]``); it is imported on first use.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from las2.errors import InputError
from las2.eval.protocol import metric_label
from las2.eval.result_files import BENCHMARK_ORDER


def split_records(docs: Sequence[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Split loaded JSON documents into eval results and bench entries (a bench file holds a list)."""
    evals, benches = [], []
    for doc in docs:
        kind = doc.get("kind")
        if kind == "eval":
            evals.append(doc)
        elif kind == "bench":
            benches.extend(doc.get("results", []))
        else:
            raise InputError(f"not an eval or bench JSON file (kind={kind!r})")
    return evals, benches


def accuracy_latency_points(
    evals: Sequence[dict[str, Any]], benches: Sequence[dict[str, Any]], latency_key: str = "median"
) -> dict[str, list[dict[str, Any]]]:
    """Per dataset name, the points ``{model, label, latency_ms, value, metric, title}`` of models with both."""
    devices = {b.get("device") for b in benches}
    points: dict[str, list[dict[str, Any]]] = {}
    for ev in evals:
        headline = ev["protocol"]["headline"]
        value = ev["metrics"].get(headline)
        for b in benches:
            if b["model"] != ev["model"] or value is None:
                continue
            label = b["model"] if len(devices) <= 1 else f"{b['model']} ({b.get('device')})"
            points.setdefault(ev["dataset"], []).append(
                {
                    "model": b["model"],
                    "label": label,
                    "latency_ms": float(b["latency_ms"][latency_key]),
                    "value": float(value),
                    "metric": headline,
                    "title": ev["title"],
                }
            )
    return points


def points_without_latency(
    evals: Sequence[dict[str, Any]], benches: Sequence[dict[str, Any]]
) -> dict[str, list[dict[str, Any]]]:
    """Per dataset name, ``{model, value, metric}`` of evaluated models that no bench entry names (e.g. SGBM).

    The figure draws them as dashed horizontal lines marked "no latency" instead of dropping them.
    """
    timed = {b["model"] for b in benches}
    missing: dict[str, list[dict[str, Any]]] = {}
    for ev in evals:
        headline = ev["protocol"]["headline"]
        value = ev["metrics"].get(headline)
        if ev["model"] in timed or value is None:
            continue
        missing.setdefault(ev["dataset"], []).append({"model": ev["model"], "value": float(value), "metric": headline})
    return missing


def _wrap_title(title: str, width_in: float, fontsize: float) -> str:
    """Break a title into lines that fit an axes ``width_in`` inches wide (about 0.55 em per character)."""
    import textwrap

    chars = max(12, int(width_in * 72 / (0.55 * fontsize)))
    return "\n".join(textwrap.wrap(title, chars)) or title


def accuracy_latency_figure(
    evals: Sequence[dict[str, Any]],
    benches: Sequence[dict[str, Any]],
    latency_key: str = "median",
    log_x: bool = True,
) -> Any:
    """A matplotlib figure with one panel per benchmark (headline error vs. latency, lower-left is better).

    Evaluated models without a bench entry (no latency, e.g. SGBM) appear as a dashed horizontal line at their
    error, labelled "<model> (no latency)", and are listed in a footnote. Long titles wrap to the panel width.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib import ticker
    except ImportError:
        raise InputError("las2 report needs matplotlib: pip install 'las2[report]'") from None
    points = accuracy_latency_points(evals, benches, latency_key)
    if not points:
        raise InputError("no model has both an eval result and a bench result (matched by model name)")
    untimed = points_without_latency(evals, benches)
    n = len(points)
    panel_w = 4.6
    fig, axes = plt.subplots(1, n, figsize=(panel_w * n, 4.2), squeeze=False)
    bench0 = benches[0]
    size = f"{bench0.get('height')}×{bench0.get('width')}"
    order = {name: i for i, name in enumerate(BENCHMARK_ORDER)}
    ranked = sorted(points.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0]))
    for ax, (dataset, pts) in zip(axes[0], ranked, strict=True):
        for p in pts:
            ax.scatter(p["latency_ms"], p["value"], s=40)
            ax.annotate(p["label"], (p["latency_ms"], p["value"]), textcoords="offset points", xytext=(5, 4))
        if log_x:
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.margins(x=0.25, y=0.12)  # room for the labels of the extreme points
        for u in untimed.get(dataset, []):
            ax.axhline(u["value"], color="0.45", linestyle="--", linewidth=1.0)
            ax.annotate(
                f"{u['model']} (no latency)",
                (0.02, u["value"]),
                xycoords=("axes fraction", "data"),
                textcoords="offset points",
                xytext=(0, 3),
                color="0.3",
                fontsize=8,
            )
        ax.set_xlabel(f"latency, {latency_key} (ms) at {size}")
        ax.set_ylabel(metric_label(pts[0]["metric"]) + " ↓")
        ax.set_title(_wrap_title(pts[0]["title"], panel_w * 0.8, 11), fontsize=11)
        ax.grid(True, alpha=0.3)
    devices = sorted({str(b.get("device_name", b.get("device"))) for b in benches})
    fig.suptitle(_wrap_title("Accuracy vs latency — " + "; ".join(devices), panel_w * n, 9), fontsize=9)
    names = sorted({u["model"] for us in untimed.values() for u in us})
    if names:
        note = f"dashed: no latency (no bench entry): {', '.join(names)}"
        fig.text(0.01, 0.005, _wrap_title(note, panel_w * n, 8), fontsize=8, color="0.3", ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.04 if names else 0, 1, 1))
    return fig


def plot_accuracy_latency(
    evals: Sequence[dict[str, Any]],
    benches: Sequence[dict[str, Any]],
    out_path: str | Path,
    latency_key: str = "median",
    log_x: bool = True,
) -> Path:
    """Draw :func:`accuracy_latency_figure` into ``out_path`` (.png, .pdf, …); returns the path."""
    import matplotlib.pyplot as plt

    fig = accuracy_latency_figure(evals, benches, latency_key, log_x)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=150, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    return out_path
