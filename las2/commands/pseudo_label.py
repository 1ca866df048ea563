"""``las2 pseudo-label ROOT --teacher T --out DIR``: stage-3 teacher pseudo-labels with validity masks."""

from __future__ import annotations

import argparse
from pathlib import Path

from las2.commands.common import MATCHERS

EDGE_MASK_CHOICES = ("image", "disparity", "none")  # las2.train.pseudo_label.EDGE_MASKS, without its numpy import

NAME = "pseudo-label"
HELP = "write teacher disparities and validity masks for unlabeled stereo pairs (training stage 3)"
DESCRIPTION = """\
Run a teacher over unlabeled rectified pairs and write, per pair, OUT/<name>/disp0.pfm (left disparity),
disp1.pfm (right disparity, by the horizontal-flip trick), mask0.png (255 = kept) and the individual masks
mask0_lr.png, mask0_edge.png, mask0_sky.png, plus OUT/pseudo_labels.json / .tsv with the kept-pixel fraction
of every mask. Masks: M_LR keeps |D_L - W(D_R, D_L)| < 1 px; M_edge drops pixels whose disparity gradient is
above its 90th percentile where the image gradient is below its 90th percentile, then erodes (3x3); M_sky
comes from --sky DIR (non-zero = sky) or a built-in heuristic. --edge-mask disparity drops the top 10 % of
disparity gradients whatever the image does; --edge-mask none keeps depth edges (for a classical teacher such
as SGBM, which does not blur them; the left-right check catches most of its boundary errors).

Teachers: a LAS2 model with weights (--teacher las2-m --weights LAS2_M.pth), a `las2 train` checkpoint
(--teacher runs/x/last.pt), OpenCV SGBM (--teacher sgbm), or a folder of disparities written by another
program, e.g. FoundationStereo (--teacher DIR with DIR/<name>/disp0.pfm|npy|png, optional disp1.*).

  las2 pseudo-label /data/unlabeled --teacher las2-h --weights LAS2_H.pth --out /data/pseudo
  las2 train las2:stage3-m data.train.0.root=/data/unlabeled data.train.0.labels=/data/pseudo
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", type=Path, help="folder of pairs (read with the --dataset reader)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--teacher", required=True, help=f"{MATCHERS}, a las2 train checkpoint or a folder")
    parser.add_argument("--weights", default=None, help="teacher weights for a model name")
    parser.add_argument("--dataset", default="folder", help="dataset reader for ROOT (default: folder)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda, auto")
    parser.add_argument("--sky", default="heuristic", help="heuristic (default), none, or a folder of sky masks")
    parser.add_argument("--format", choices=("pfm", "png16"), default="pfm", help="disparity file format")
    parser.add_argument("--lr-threshold", type=float, default=1.0, help="M_LR threshold in px (default 1)")
    parser.add_argument("--percentile", type=float, default=90.0, help="M_edge gradient percentile (default 90)")
    parser.add_argument("--erosion", type=int, default=3, help="M_edge erosion kernel size (default 3)")
    parser.add_argument(
        "--edge-mask",
        choices=EDGE_MASK_CHOICES,
        default="image",
        help="M_edge rule: image (the paper's, default), disparity, or none",
    )
    parser.add_argument("--png-scale", type=float, default=256.0, help="uint16 PNG scale of a teacher folder")
    parser.add_argument("--limit", type=int, default=None, help="label at most this many pairs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from las2.commands.common import check_number
    from las2.data import build_dataset
    from las2.errors import InputError
    from las2.train.pseudo_label import MASK_NAMES, generate_pseudo_labels, make_teacher

    check_number(args.lr_threshold, "--lr-threshold", gt=0, unit="px")
    check_number(args.percentile, "--percentile", ge=0, le=100)
    check_number(args.erosion, "--erosion", ge=0, le=31, unit="px")
    check_number(args.png_scale, "--png-scale", gt=0)
    check_number(args.limit, "--limit", ge=1)
    if not args.root.is_dir():
        raise InputError(f"folder not found: {args.root}")
    sky = args.sky
    if sky not in ("heuristic", "none") and not Path(sky).is_dir():
        raise InputError(f"--sky must be 'heuristic', 'none' or a folder of sky masks (got {sky!r})")
    pairs = build_dataset(args.dataset, args.root)
    if len(pairs) == 0:
        raise InputError(f"no stereo pairs found in {args.root} (reader {args.dataset!r})")
    teacher = make_teacher(args.teacher, weights=args.weights, device=args.device, png_scale=args.png_scale)
    report = generate_pseudo_labels(
        pairs,
        teacher,
        args.out,
        sky=sky,
        fmt=args.format,
        lr_threshold=args.lr_threshold,
        percentile=args.percentile,
        erosion=args.erosion,
        edge=args.edge_mask,
        progress=not args.no_progress,
        limit=args.limit,
    )
    means = report.means()
    print(f"{len(report.rows)} pairs labelled into {args.out}")
    print("mean kept-pixel fraction: " + ", ".join(f"{k} {means[k]:.3f}" for k in MASK_NAMES))
    if not all(r["lr_available"] for r in report.rows):
        print("note: some pairs had no right-view disparity; M_LR kept all of their pixels")
    return 0
