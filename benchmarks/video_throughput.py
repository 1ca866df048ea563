"""Video throughput: ``las2 predict --video``'s pipeline against single-pair predict, measured back to back.

A stereo clip is made from a MiddEval3 pair (a horizontal pan, resized to --width x --height, MPEG-4 in .mp4). Then,
alternating in each repetition on the same warm model:

- single-pair predict: ``StereoMatcher.predict`` on the already decoded pairs, one after another (inference only);
- serial video: decode → predict → colour → encode, one frame after another;
- pipelined video: :func:`las2.rig.video.predict_video` (decoding and encoding in background threads).

Usage::

    python benchmarks/video_throughput.py --root ../shared/data/MiddEval3/trainingQ/Motorcycle --frames 8
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_clip(root: Path, folder: Path, frames: int, width: int, height: int) -> tuple[Path, Path]:
    from PIL import Image

    from las2.rig.video import VideoWriter

    views = []
    for name in ("im0.png", "im1.png"):
        img = Image.open(root / name).convert("RGB")
        scale = height / img.height * 1.25
        views.append(np.asarray(img.resize((round(img.width * scale), round(img.height * scale)))))
    step = max((views[0].shape[1] - width) // max(frames, 1), 1)
    paths = (folder / "left.mp4", folder / "right.mp4")
    for view, path in zip(views, paths, strict=True):
        with VideoWriter(path, 30.0) as writer:
            for i in range(frames):
                writer.write(view[:height, i * step : i * step + width])
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", required=True, help="a MiddEval3 pair folder (im0.png, im1.png)")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--width", type=int, default=384)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--optimize", action="store_true", help="the inference-only fast path (--optimize)")
    args = parser.parse_args(argv)

    from las2.inference.api import StereoMatcher
    from las2.outputs import colorize
    from las2.rig.video import StereoFrames, VideoWriter, colour_range, predict_video

    matcher = StereoMatcher("las2-s", device="cpu", threads=args.threads, optimize=args.optimize)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        left, right = make_clip(Path(args.root), folder, args.frames, args.width, args.height)
        decoded = list(StereoFrames(left, right))
        matcher.predict(*decoded[0])  # warm-up
        rates: dict[str, list[float]] = {"single-pair predict": [], "serial video": [], "pipelined video": []}
        for _ in range(args.reps):
            start = time.perf_counter()
            for pair in decoded:
                matcher.predict(*pair)
            rates["single-pair predict"].append(len(decoded) / (time.perf_counter() - start))

            start = time.perf_counter()
            with VideoWriter(folder / "serial.mp4", 30.0) as writer:
                lo_hi = None
                for pair in StereoFrames(left, right):
                    disparity = matcher.predict(*pair).disparity
                    lo_hi = lo_hi or colour_range(disparity)
                    writer.write(colorize(disparity, *lo_hi))
            rates["serial video"].append(len(decoded) / (time.perf_counter() - start))

            stats = predict_video(matcher, StereoFrames(left, right), folder / "pipelined.mp4", fps=30.0)
            rates["pipelined video"].append(stats.fps)
            print("repetition:", ", ".join(f"{k} {v[-1]:.3g} pairs/s" for k, v in rates.items()), flush=True)
    print(
        f"clip: {args.frames} frame pairs of {args.width}x{args.height}; model las2-s ({matcher.weights_description}), "
        f"{args.threads} threads, optimize={args.optimize}; {args.reps} alternating repetitions"
    )
    print("| path | pairs/s (best) | pairs/s (each repetition) |")
    print("|---|---|---|")
    for name, values in rates.items():
        print(f"| {name} | {max(values):.3g} | {', '.join(f'{v:.3g}' for v in values)} |")
    best = {k: max(v) for k, v in rates.items()}
    print(
        f"pipelined / single-pair = {best['pipelined video'] / best['single-pair predict']:.2f}; "
        f"pipelined / serial = {best['pipelined video'] / best['serial video']:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
