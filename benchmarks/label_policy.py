"""Pseudo-label policies of a classical teacher, scored against ground truth.

For every pair with ground truth under ``--root`` (the ``las2 eval --dataset real-mix`` pairs: MiddEval3 Q,
ETH3D two-view, KITTI 2015 training, plus scikit-image's Motorcycle) it runs las2's SGBM teacher as
``las2 pseudo-label --teacher sgbm`` does (left and right views, the right one by the flip trick), applies each
label policy, and reports per policy:

- ``density``: the share of valid ground-truth pixels that keep a label;
- ``bad2``: the share of kept labels more than 2 px from the ground truth;
- ``band_density`` / ``band_bad2``: the same within 3 px of a ground-truth depth discontinuity
  (:func:`las2.eval.metrics.discontinuity_band`; images without one are left out of the band means);
- ``band_right`` / ``band_wrong``: the share of band pixels that get a right (≤ 2 px) or a wrong label.

Means over images. Policies: the paper's edge mask (``image``), no edge mask, the edge mask computed on the
teacher's disparity alone, left-right thresholds of 0.5 / 1 / 2 px, and agreement of the default SGBM with a
second SGBM within 1 px (block size 3, block size 9, or run on the half-size pair).

Usage::

    python benchmarks/label_policy.py --root ../shared/data
    python benchmarks/label_policy.py --root DATA --json policies.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

Teacher = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _sgbm_teacher(**kwargs: Any) -> Teacher:
    from las2.inference.sgbm import SGBMMatcher
    from las2.train.pseudo_label import MatcherTeacher

    teacher = MatcherTeacher(SGBMMatcher(**kwargs))
    return lambda left, right: teacher(left, right, "")  # type: ignore[return-value]


def _half_size_teacher(base: Teacher) -> Teacher:
    """The teacher on the pair shrunk to half size; disparities doubled and brought back to full size."""
    from PIL import Image

    def run(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, w = left.shape[:2]
        small = [np.asarray(Image.fromarray(v).resize((w // 2, h // 2), Image.BILINEAR)) for v in (left, right)]
        outs = base(*small)
        back = []
        for d in outs:
            big = Image.fromarray(np.nan_to_num(d, nan=0.0).astype(np.float32)).resize((w, h), Image.NEAREST)
            back.append(np.asarray(big, dtype=np.float32) * (w / (w // 2)))
        return back[0], back[1]

    return run


def policy_masks(
    left: np.ndarray, d_left: np.ndarray, d_right: np.ndarray, second: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The kept-label mask (bool H×W) of every policy for one pair."""
    from las2.train import masks as M
    from las2.train.pseudo_label import compute_masks

    out: dict[str, np.ndarray] = {}
    for edge in ("image", "none", "disparity"):
        out[f"lr 1 px, edge mask {edge}"] = compute_masks(left, d_left, d_right, edge=edge)["final"]
    for tau in (0.5, 2.0):
        out[f"lr {tau:g} px, edge mask none"] = compute_masks(left, d_left, d_right, edge="none", lr_threshold=tau)[
            "final"
        ]
    no_edge = out["lr 1 px, edge mask none"]
    for name, other in second.items():
        out[f"lr 1 px, no edge mask, agrees with {name}"] = no_edge & M.agreement_mask(d_left, other, 1.0)
    return out


def score(keep: np.ndarray, d_label: np.ndarray, gt: np.ndarray, valid: np.ndarray, band: np.ndarray) -> dict:
    right = keep & valid & (np.abs(d_label - gt) <= 2.0)
    wrong = keep & valid & ~(np.abs(d_label - gt) <= 2.0)
    row = {
        "density": float((keep & valid).sum() / max(valid.sum(), 1)),
        "bad2": float(wrong.sum() / max((keep & valid).sum(), 1)),
    }
    vb = valid & band
    if vb.any():
        row.update(
            band_density=float((keep & vb).sum() / vb.sum()),
            band_bad2=float((wrong & band).sum() / max((keep & vb).sum(), 1)),
            band_right=float((right & band).sum() / vb.sum()),
            band_wrong=float((wrong & band).sum() / vb.sum()),
        )
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, required=True, help="folder with MiddEval3/, ETH3D/, KITTI2015/")
    parser.add_argument("--json", type=Path, default=None, help="also write the table as JSON")
    parser.add_argument("--no-skimage", action="store_true", help="leave out scikit-image's Motorcycle")
    args = parser.parse_args(argv)

    from las2.eval.benchmark_sets import RealMixBenchmark, scored_ground_truth
    from las2.eval.metrics import discontinuity_band

    data = RealMixBenchmark(args.root, include_skimage=not args.no_skimage)
    base = _sgbm_teacher()
    seconds = {"SGBM block 3": _sgbm_teacher(block_size=3), "SGBM block 9": _sgbm_teacher(block_size=9)}
    seconds["SGBM on the half-size pair"] = _half_size_teacher(base)
    per_policy: dict[str, list[dict]] = {}
    for i in range(len(data)):
        sample = data[i]
        left, right = sample["left"], sample["right"]
        gt, valid = scored_ground_truth(sample)
        band = discontinuity_band(gt, valid)
        d_left, d_right = base(left, right)
        second = {name: t(left, right)[0] for name, t in seconds.items()}
        for name, keep in policy_masks(left, d_left, d_right, second).items():
            row = score(keep, d_left, gt, valid, band)
            row["image"] = sample["meta"].get("name", str(i))
            per_policy.setdefault(name, []).append(row)
        print(f"scored {sample['meta'].get('name', i)}", file=sys.stderr)

    keys = ("density", "bad2", "band_density", "band_bad2", "band_right", "band_wrong")
    table = {}
    for name, rows in per_policy.items():
        table[name] = {k: float(np.mean([r[k] for r in rows if k in r])) * 100 for k in keys}
        table[name]["images"] = len(rows)
        table[name]["band_images"] = sum("band_bad2" in r for r in rows)
    print("| policy | density % | bad-2 % of kept | band density % | band bad-2 % | band right % | band wrong % |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, t in table.items():
        print(f"| {name} | " + " | ".join(f"{t[k]:.1f}" for k in keys) + " |")
    n = next(iter(table.values()))
    print(f"\n{n['images']} images, {n['band_images']} with a discontinuity band; means over images", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps({"policies": table, "per_image": per_policy}, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
