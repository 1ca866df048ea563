"""Where a model's error is: bad-2 and EPE on the real-mix pairs, split by pixel group, and its fit on training pairs.

For every pair with ground truth under ``--root`` (the ``las2 eval --dataset real-mix`` pairs: MiddEval3 Q,
ETH3D two-view, KITTI 2015 training, plus scikit-image's Motorcycle), on the valid pixels with
0 < d_gt < 192 px, it splits the model's error into:

- ``labelled`` / ``unlabelled``: the pixels las2's SGBM teacher labels after the pseudo-label masks
  (``las2 pseudo-label --teacher sgbm``, the paper's masks unless ``--edge-mask`` says otherwise), against the
  pixels it leaves out;
- ``band`` / ``interior``: within 3 px of a ground-truth depth discontinuity
  (:func:`las2.eval.metrics.discontinuity_band`), against the rest;
- disparity ranges of the ground truth (``--ranges``, px).

Each group gets its share of the scored pixels, its bad-2 (%) and EPE (px) pooled over the pixels of all
images, and its share of all bad-2 pixels. The figures of SGBM itself (las2's default range) come beside the
model's.

Then the fit: the model against the SGBM labels it was trained on (the kept labels of ``--train-pairs`` pairs
of ``--unlabeled``), and against the SGBM labels of the held-out real-mix pairs, with the same masks.

Usage::

    python benchmarks/error_breakdown.py --root ../shared/data
    python benchmarks/error_breakdown.py --root ../shared/data --weights runs/x/ema.safetensors --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


class Pooled:
    """Running pooled statistics of one pixel group: pixels, absolute-error sum, bad-2 count."""

    def __init__(self) -> None:
        self.n = 0
        self.err_sum = 0.0
        self.bad = 0

    def add(self, err: np.ndarray) -> None:
        self.n += int(err.size)
        self.err_sum += float(err.sum())
        self.bad += int(np.count_nonzero(err > 2.0))

    def row(self, total: Pooled) -> dict[str, float]:
        n = max(self.n, 1)
        return {
            "pixels_pct": 100.0 * self.n / max(total.n, 1),
            "bad2": 100.0 * self.bad / n,
            "epe": self.err_sum / n,
            "share_of_bad2_pct": 100.0 * self.bad / max(total.bad, 1),
        }


def groups_of(gt: np.ndarray, valid: np.ndarray, labelled: np.ndarray, ranges: list[float]) -> dict[str, np.ndarray]:
    """The pixel groups (bool H×W, each within ``valid``) of one image."""
    from las2.eval.metrics import discontinuity_band

    band = discontinuity_band(gt, valid)
    out = {
        "all": valid,
        "labelled by SGBM": valid & labelled,
        "not labelled": valid & ~labelled,
        "band (3 px of a depth edge)": valid & band,
        "interior": valid & ~band,
    }
    for lo, hi in zip(ranges[:-1], ranges[1:], strict=True):
        out[f"d_gt {lo:g}–{hi:g} px"] = valid & (gt >= lo) & (gt < hi)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, required=True, help="folder with MiddEval3/, ETH3D/, KITTI2015/")
    parser.add_argument("--model", default="las2-s", help="model name (default las2-s, with its shipped weights)")
    parser.add_argument("--weights", default="default", help="checkpoint (default: the shipped weights)")
    parser.add_argument("--unlabeled", type=Path, default=None, help="training pairs (default ROOT/unlabeled)")
    parser.add_argument("--train-pairs", type=int, default=6, help="training pairs to fit against (default 6)")
    parser.add_argument("--edge-mask", default="image", help="edge mask of the SGBM labels (default image)")
    parser.add_argument("--ranges", default="0,10,30,60,192", help="disparity range edges, px")
    parser.add_argument("--json", type=Path, default=None, help="also write the tables as JSON")
    parser.add_argument("--no-skimage", action="store_true", help="leave out scikit-image's Motorcycle")
    args = parser.parse_args(argv)
    ranges = [float(x) for x in args.ranges.split(",")]

    from las2 import StereoMatcher
    from las2.data import build_dataset
    from las2.eval.benchmark_sets import RealMixBenchmark, scored_ground_truth
    from las2.inference.sgbm import SGBMMatcher
    from las2.train.pseudo_label import MatcherTeacher, compute_masks

    matcher = StereoMatcher(args.model, weights=args.weights)
    sgbm = SGBMMatcher()
    teacher = MatcherTeacher(sgbm)

    def labels(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d_left, d_right = teacher(left, right, "")
        keep = compute_masks(left, d_left, d_right, edge=args.edge_mask)["final"]
        return d_left, keep

    data = RealMixBenchmark(args.root, include_skimage=not args.no_skimage)
    stats: dict[str, dict[str, Pooled]] = {"model": {}, "sgbm": {}}
    held_out_fit = Pooled()
    for i in range(len(data)):
        sample = data[i]
        left, right = sample["left"], sample["right"]
        gt, valid = scored_ground_truth(sample)
        d_label, keep = labels(left, right)
        pred = np.asarray(matcher.predict(left, right).disparity, dtype=np.float32)
        preds = {"model": pred, "sgbm": np.nan_to_num(np.asarray(sgbm.predict(left, right).disparity), nan=0.0)}
        for who, p in preds.items():
            err = np.abs(p - gt)
            for name, mask in groups_of(gt, valid, keep, ranges).items():
                stats[who].setdefault(name, Pooled()).add(err[mask])
        held_out_fit.add(np.abs(pred - d_label)[keep])
        print(f"scored {sample['meta'].get('name', i)}", file=sys.stderr)

    train_fit = Pooled()
    unlabeled = args.unlabeled or args.root / "unlabeled"
    train_names = []
    if unlabeled.is_dir() and args.train_pairs > 0:
        pairs = build_dataset("folder", unlabeled)
        step = max(len(pairs) // args.train_pairs, 1)
        for j in list(range(0, len(pairs), step))[: args.train_pairs]:
            s = pairs[j]
            d_label, keep = labels(s["left"], s["right"])
            pred = np.asarray(matcher.predict(s["left"], s["right"]).disparity, dtype=np.float32)
            train_fit.add(np.abs(pred - d_label)[keep])
            train_names.append(s["meta"].get("name", str(j)))

    table: dict[str, Any] = {}
    print(
        f"| pixels ({len(data)} real-mix images) | share % | {args.model} bad-2 % | EPE px | share of bad-2 % |"
        " SGBM bad-2 % | SGBM EPE px |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, pooled in stats["model"].items():
        row = pooled.row(stats["model"]["all"])
        ref = stats["sgbm"][name].row(stats["sgbm"]["all"])
        table[name] = {"model": row, "sgbm": ref}
        print(
            f"| {name} | {row['pixels_pct']:.1f} | {row['bad2']:.1f} | {row['epe']:.2f} |"
            f" {row['share_of_bad2_pct']:.1f} | {ref['bad2']:.1f} | {ref['epe']:.2f} |"
        )
    fit = {"held_out": held_out_fit.row(held_out_fit), "train": train_fit.row(train_fit), "train_pairs": train_names}
    print(f"\n| {args.model} against the kept SGBM labels | pairs | bad-2 % | EPE px |")
    print("|---|---:|---:|---:|")
    print(f"| training pairs | {len(train_names)} | {fit['train']['bad2']:.1f} | {fit['train']['epe']:.2f} |")
    print(f"| held-out real-mix pairs | {len(data)} | {fit['held_out']['bad2']:.1f} | {fit['held_out']['epe']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"groups": table, "fit": fit}, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
