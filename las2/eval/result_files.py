"""Write evaluation results: JSON (everything), markdown tables in the paper's layout, per-image CSV.

The markdown layout follows the paper's zero-shot table: one row per model, one column per benchmark with
its headline metric (KITTI 2012 / 2015 D1, ETH3D Bad 1.0, Middlebury Bad 2.0, DrivingStereo D1 per weather),
followed by the same layout for EPE. Lower is better everywhere.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from las2.eval.metrics import BAND_RADIUS_PX, DISCONTINUITY_JUMP_PX
from las2.eval.protocol import metric_label

BENCHMARK_ORDER = (
    "kitti2012",
    "kitti2015",
    "eth3d",
    "middlebury-f",
    "middlebury-h",
    "middlebury-q",
    "drivingstereo-weather",
)
WEATHER_ORDER = ("sunny", "cloudy", "foggy", "rainy")
ALL = "all"


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.2f}"


def _columns(results: Sequence[dict[str, Any]]) -> list[tuple[str, str | None]]:
    """(dataset, group) columns in paper order; group None = the whole benchmark."""
    present = {r["dataset"] for r in results}
    cols: list[tuple[str, str | None]] = []
    for name in [b for b in BENCHMARK_ORDER if b in present] + sorted(present - set(BENCHMARK_ORDER)):
        groups = sorted(
            {g for r in results if r["dataset"] == name for g in (r.get("groups") or {})},
            key=lambda g: (WEATHER_ORDER.index(g) if g in WEATHER_ORDER else len(WEATHER_ORDER), g),
        )
        cols.extend((name, g) for g in groups)
        cols.append((name, None))
    return cols


def _cell(results: Sequence[dict[str, Any]], model: str, dataset: str, group: str | None, which: str) -> Any:
    for r in results:
        if r["model"] == model and r["dataset"] == dataset:
            key = r["protocol"]["headline"] if which == "headline" else which
            src = r if group is None else (r.get("groups") or {}).get(group)
            return None if src is None else src["metrics"].get(key)
    return None


def markdown_tables(results: Sequence[dict[str, Any]]) -> str:
    """Markdown of eval result dicts (``EvalResult.to_dict()`` / JSON): headline table, then EPE table."""
    if not results:
        return ""
    cols = _columns(results)
    titles = {r["dataset"]: (r["title"], r["protocol"]["headline"]) for r in results}
    models = list(dict.fromkeys(r["model"] for r in results))
    lines = []
    band_key = "band_bad2.0"
    has_band = any(r["metrics"].get(band_key) is not None for r in results)
    for which in ("headline", "epe", band_key) if has_band else ("headline", "epe"):
        header = ["Model"]
        for dataset, group in cols:
            title, headline = titles[dataset]
            label = metric_label(headline if which == "headline" else which)
            suffix = f" {group}" if group is not None else (f" {ALL}" if _has_groups(cols, dataset) else "")
            header.append(f"{title}{suffix} {label}")
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "|".join(["---"] + ["---:"] * len(cols)) + "|")
        for model in models:
            cells = [_fmt(_cell(results, model, d, g, which)) for d, g in cols]
            lines.append("| " + " | ".join([model, *cells]) + " |")
        lines.append("")
    return "\n".join(lines)


def _has_groups(cols: list[tuple[str, str | None]], dataset: str) -> bool:
    return any(d == dataset and g is not None for d, g in cols)


def summary_text(result: dict[str, Any]) -> str:
    """A few lines that state the numbers, how they were aggregated and how many images were used."""
    proto = result["protocol"]
    c = result["counts"]
    parts = []
    for key in proto["metrics"]:
        how = "pooled over pixels" if proto["aggregation"][key] == "pooled" else "mean over images"
        parts.append(f"{metric_label(key)} {_fmt(result['metrics'].get(key))} ({how})")
    lines = [f"{result['model']} on {result['title']}: " + ", ".join(parts)]
    for group, g in (result.get("groups") or {}).items():
        vals = ", ".join(f"{metric_label(k)} {_fmt(g['metrics'].get(k))}" for k in proto["metrics"])
        lines.append(f"  {group} ({g['images']} images): {vals}")
    band = result["metrics"].get("band_bad2.0")
    if band is not None:
        n_band = sum(1 for row in result.get("per_image", []) if row.get("band_pixels"))
        lines.append(
            f"  boundary band (within {BAND_RADIUS_PX} px of a ground-truth depth jump over"
            f" {DISCONTINUITY_JUMP_PX:g} px, {n_band} images):"
            f" Bad 2.0 {_fmt(band)}, EPE {_fmt(result['metrics'].get('band_epe'))} (mean over images)"
        )
    scope = "all valid"
    if proto["non_occluded_only"]:
        missing = c.get("nonocc_mask_missing", 0)
        scope = "non-occluded" if not missing else "non-occluded where a mask exists, else all valid"
    lines.append(
        f"  images: {c['evaluated']} evaluated of {c['listed']} listed"
        f" (no ground truth {c['no_ground_truth']}, failed to load {c['failed']},"
        f" no scored pixel {c['no_scored_pixels']}); pixels: {scope}, 0 < d_gt < {proto['max_disp']:g} px"
    )
    if c.get("incomplete_pairs_skipped"):
        lines.append(f"  note: the dataset left out {c['incomplete_pairs_skipped']} pair(s) with a missing image")
    from las2.eval.confidence import confidence_summary_line

    if (line := confidence_summary_line(result)) is not None:
        lines.append(line)
    if c.get("nonocc_mask_missing"):
        lines.append(
            f"  note: {c['nonocc_mask_missing']} image(s) have no non-occlusion mask; "
            "all their valid pixels were scored"
        )
    return "\n".join(lines)


def write_json(result: dict[str, Any], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    return path


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Per-image rows as CSV (columns = union of the row keys, in first-seen order)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = list(dict.fromkeys(k for row in rows for k in row))
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return path


def write_all(result: dict[str, Any], save_dir: str | Path) -> dict[str, Path]:
    """Write ``results.json``, ``results.md`` and ``per_image.csv`` into ``save_dir``; return their paths."""
    save_dir = Path(save_dir)
    md = f"# {result['model']} on {result['title']}\n\n" + markdown_tables([result]) + "\n"
    md += "```\n" + summary_text(result) + "\n```\n"
    if result.get("confidence"):
        from las2.eval.confidence import confidence_markdown

        md += "\n" + confidence_markdown(result)
    md_path = save_dir / "results.md"
    save_dir.mkdir(parents=True, exist_ok=True)
    md_path.write_text(md)
    return {
        "json": write_json(result, save_dir / "results.json"),
        "markdown": md_path,
        "csv": write_csv(result["per_image"], save_dir / "per_image.csv"),
    }


def load_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text())
