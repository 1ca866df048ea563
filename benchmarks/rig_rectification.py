"""Rectification error on real pixels, and the README's "My own camera" figure.

MiddEval3 Motorcycle (quarter size, rectified) is warped into the raw images of a rig with a known rotation
(rotation vector (0.008, -0.012, 0.015) rad), a 2 % focal-length difference, offset principal points and radial
distortion (k1 = -0.08 / -0.05); the rig's OpenCV calibration is written beside them
(:mod:`las2.rig.unrectified`). las2 then rectifies the raw pair from that calibration. Printed: the median
vertical offset of matched features before and after, and the end-point error between the shipped model's
disparity on the rectified raw pair and on the original pair (valid region), for bicubic and bilinear resampling.

Usage::

    python benchmarks/rig_rectification.py --root ../shared/data/MiddEval3/trainingQ/Motorcycle \\
        --figure docs/images/my-own-camera.png
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def _figure(raw: dict, left_rect: np.ndarray, right_rect: np.ndarray, disparity: np.ndarray, scale: float) -> object:
    from PIL import Image, ImageDraw

    from las2.outputs import colorize

    def small(a: np.ndarray) -> Image.Image:
        img = Image.fromarray(np.clip(a, 0, 255).astype(np.uint8))
        return img.resize((round(img.width * scale), round(img.height * scale)), Image.Resampling.LANCZOS)

    rows = [
        ("unrectified (raw) left / right", small(raw["left"]), small(raw["right"]), False),
        ("rectified left / right, rows every 24 px", small(left_rect), small(right_rect), True),
        ("rectified left / disparity (turbo)", small(left_rect), small(colorize(disparity)), False),
    ]
    w, h = rows[0][1].size
    label, gap = 18, 4
    canvas = Image.new("RGB", (2 * w + gap, len(rows) * (h + label)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for i, (title, a, b, lines) in enumerate(rows):
        y = i * (h + label)
        draw.text((4, y + 3), title, fill=(0, 0, 0))
        canvas.paste(a, (0, y + label))
        canvas.paste(b, (w + gap, y + label))
        if lines:
            for yy in range(y + label, y + label + h, 24):
                draw.line([(0, yy), (2 * w + gap, yy)], fill=(0, 255, 0), width=1)
    return canvas.quantize(colors=192, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", required=True, help="a MiddEval3 pair folder (im0.png, im1.png, calib.txt)")
    parser.add_argument("--figure", default=None, help="write the README figure here (PNG)")
    parser.add_argument("--scale", type=float, default=0.5, help="figure scale (default 0.5)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)

    from PIL import Image

    from las2.inference.api import StereoMatcher
    from las2.rig import StereoRectifier, read_calibration, vertical_offset
    from las2.rig.camera import read_intrinsics
    from las2.rig.unrectified import make_rig, unrectify_pair

    root = Path(args.root)
    left = np.asarray(Image.open(root / "im0.png").convert("RGB"))
    right = np.asarray(Image.open(root / "im1.png").convert("RGB"))
    h, w = left.shape[:2]
    k = read_intrinsics(root / "calib.txt")
    rig = make_rig(w, h, focal=k.fx, baseline=k.baseline)
    raw = unrectify_pair(left, right, rig, alpha=0.0)
    with tempfile.TemporaryDirectory() as tmp:  # through the file, as a user would
        path = Path(tmp) / "stereo.yaml"
        path.write_text(rig.to_opencv_yaml())
        calib = read_calibration(path)

    matcher = StereoMatcher("las2-s", device="cpu", threads=args.threads, optimize=True)
    reference = matcher.predict(left, right).disparity
    print(f"pair: {root} ({w}x{h}); model: {matcher.model_name}, {matcher.weights_description}")
    print(f"vertical offset, original rectified pair: {vertical_offset(left, right)}")
    print(f"vertical offset, raw pair:                {vertical_offset(raw['left'], raw['right'])}")
    print("| resampling | median vertical offset after | EPE vs predict on the original (px) | valid region |")
    print("|---|---|---|---|")
    shown = None
    for interpolation in ("cubic", "linear"):
        rectifier = StereoRectifier(calib, alpha=0.0, interpolation=interpolation)
        left_rect, right_rect = rectifier.rectify(raw["left"], raw["right"])
        disparity = matcher.predict(left_rect, right_rect).disparity
        valid = rectifier.valid_mask("left") & rectifier.valid_mask("right")
        epe = float(np.abs(disparity - reference)[valid].mean())
        offset = vertical_offset(left_rect, right_rect)
        print(
            f"| {interpolation} | {offset.median:.2f} px ({offset.matches} matches) | {epe:.3f} | {valid.mean():.1%} |"
        )
        if shown is None:
            shown = (left_rect, right_rect, disparity)
    raw_disp = matcher.predict(raw["left"], raw["right"]).disparity
    print(f"without rectification (raw pair straight into the model): EPE {np.abs(raw_disp - reference).mean():.2f} px")
    if args.figure:
        figure = _figure(raw, *shown, scale=args.scale)
        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        figure.save(args.figure, optimize=True)
        print(f"figure: {args.figure} ({Path(args.figure).stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
