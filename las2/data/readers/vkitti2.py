"""Virtual KITTI 2: uint16 PNG depth in cm, d = fx·B / depth; 65535 (sky) invalid."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, is_image, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset
from las2.errors import DatasetError


def _read_vkitti2(path: formats.PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "vkitti2")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "vkitti2")
    raw = formats.read_png_uint16(path)
    depth = raw.astype(np.float32) / np.float32(100.0)
    depth[raw >= 65535] = np.inf  # far plane (sky): no usable disparity
    return formats.depth_to_disparity(depth, fx * baseline)


def _write_vkitti2(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "vkitti2")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "vkitti2")
    depth = formats.disparity_to_depth(disp, fx * baseline, formats.valid_or_positive(np.asarray(disp), valid))
    raw = np.full(depth.shape, 65535, dtype=np.uint16)
    ok = np.isfinite(depth)
    raw[ok] = np.clip(np.round(depth[ok] * 100.0), 1, 65534).astype(np.uint16)
    formats.write_png_uint16(path, raw)


#: The ``vkitti2`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
VKITTI2 = formats.Encoding(_read_vkitti2, _write_vkitti2)


#: Camera of the fake layout: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERA: dict[str, float] = {"fx": 100.0, "baseline": 0.5}


#: Virtual KITTI 2 camera, used when ``intrinsic.txt``/``extrinsic.txt`` are absent (datasets.md §1.5).
VKITTI2_FOCAL_PX = 725.0087


VKITTI2_BASELINE_M = 0.532725


class VKITTI2Dataset(StereoDataset):
    """Virtual KITTI 2: depth PNG in cm, d = fx·B / depth; 65535 (sky) invalid.

    fx and the baseline come from ``intrinsic.txt`` / ``extrinsic.txt`` of the text-GT archive when present
    (baseline = distance of the two camera centres), else from ``focal_px`` / ``baseline_m``.
    """

    name = "vkitti2"
    layout = """
<root>/vkitti_2.0.3_rgb/Scene<XX>/<variation>/frames/rgb/Camera_{0,1}/rgb_<NNNNN>.jpg
<root>/vkitti_2.0.3_depth/Scene<XX>/<variation>/frames/depth/Camera_0/depth_<NNNNN>.png
<root>/vkitti_2.0.3_textgt/Scene<XX>/<variation>/{intrinsic.txt,extrinsic.txt}   (optional)
(archives extracted into one tree without the vkitti_2.0.3_* level are accepted too)
"""

    def __init__(
        self,
        root: str | os.PathLike,
        variations: Sequence[str] | None = None,
        focal_px: float = VKITTI2_FOCAL_PX,
        baseline_m: float = VKITTI2_BASELINE_M,
        **kw: Any,
    ) -> None:
        self.variations = tuple(variations) if variations else None
        self.focal_px, self.baseline_m = float(focal_px), float(baseline_m)
        super().__init__(root, **kw)

    @staticmethod
    def _swap_top(rel: str, kind: str) -> str:
        top, _, rest = rel.partition("/")
        if re.fullmatch(r"vkitti_2[.\d]*_rgb", top):
            return top[: -len("rgb")] + kind + "/" + rest
        return rel

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.files:
            if "/frames/rgb/Camera_0/rgb_" not in rel or not is_image(rel):
                continue
            head, _, tail = rel.partition("/frames/rgb/Camera_0/rgb_")
            variation = head.rsplit("/", 1)[-1]
            if self.variations and variation not in self.variations:
                continue
            right = f"{head}/frames/rgb/Camera_1/rgb_{tail}"
            gt = self._swap_top(f"{head}/frames/depth/Camera_0/depth_{strip_ext(tail)}.png", "depth")
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            textgt = self._swap_top(head, "textgt")
            frame = int(re.sub(r"\D", "", strip_ext(tail)) or 0)
            scene = "/".join(head.split("/")[-2:])
            recs.append(Record(strip_ext(rel), rel, right, gt, scene=scene, extra={"textgt": textgt, "frame": frame}))
        self._warn_incomplete(missing, "right image or depth")
        return recs

    def _camera(self, rec: Record) -> tuple[float, float]:
        key = rec.extra["textgt"]
        if key not in self._cache:
            self._cache[key] = self._parse_textgt(key)
        table = self._cache[key]
        return table.get(rec.extra["frame"], (self.focal_px, self.baseline_m))

    def _parse_textgt(self, head: str) -> dict[int, tuple[float, float]]:
        intr, extr = self.path(f"{head}/intrinsic.txt"), self.path(f"{head}/extrinsic.txt")
        if not (intr.is_file() and extr.is_file()):
            return {}
        fx: dict[int, float] = {}
        centres: dict[tuple[int, int], np.ndarray] = {}
        try:
            for line in intr.read_text().splitlines()[1:]:
                v = line.split()
                if len(v) >= 3 and int(v[1]) == 0:
                    fx[int(v[0])] = float(v[2])
            for line in extr.read_text().splitlines()[1:]:
                v = line.split()
                if len(v) < 14:
                    continue
                m = np.array([float(t) for t in v[2:14]]).reshape(3, 4)
                centres[(int(v[0]), int(v[1]))] = -m[:, :3].T @ m[:, 3]
        except (ValueError, OSError) as exc:
            raise DatasetError(f"cannot parse Virtual KITTI 2 camera files {intr} / {extr}: {exc}") from exc
        out = {}
        for frame, f in fx.items():
            c0, c1 = centres.get((frame, 0)), centres.get((frame, 1))
            b = float(np.linalg.norm(c0 - c1)) if c0 is not None and c1 is not None else self.baseline_m
            out[frame] = (f, b)
        return out

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        fx, b = self._camera(rec)
        return formats.read_encoded(self.path(rec.gt), VKITTI2, fx=fx, baseline=b)

    def _calib(self, rec: Record) -> dict[str, Any]:
        fx, b = self._camera(rec)
        return {"fx": fx, "baseline_m": b}


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    cam = FAKE_CAMERA
    h, w = samples[0]["left"].shape[:2]
    scene = Path("Scene01") / "clone"
    rgb = root / "vkitti_2.0.3_rgb" / scene / "frames" / "rgb"
    depth = root / "vkitti_2.0.3_depth" / scene / "frames" / "depth" / "Camera_0"
    textgt = root / "vkitti_2.0.3_textgt" / scene
    textgt.mkdir(parents=True, exist_ok=True)
    intr = ["frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"]
    extr = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
    for i, s in enumerate(samples):
        write_fake_image(rgb / "Camera_0" / f"rgb_{i:05d}.jpg", s["left"])
        write_fake_image(rgb / "Camera_1" / f"rgb_{i:05d}.jpg", s["right"])
        formats.write_encoded(depth / f"depth_{i:05d}.png", s["disparity"], VKITTI2, **cam)
        for c, tx in ((0, 0.0), (1, -cam["baseline"])):  # world-to-camera; right centre at +B along x
            intr.append(f"{i} {c} {cam['fx']} {cam['fx']} {w / 2} {h / 2}")
            extr.append(f"{i} {c} 1 0 0 {tx} 0 1 0 0 0 0 1 0 0 0 0 1")
    (textgt / "intrinsic.txt").write_text("\n".join(intr) + "\n")
    (textgt / "extrinsic.txt").write_text("\n".join(extr) + "\n")


register_dataset(
    DatasetRecord(
        "vkitti2", VKITTI2Dataset, write_fake=write_fake, fake_camera=FAKE_CAMERA, encodings={"vkitti2": VKITTI2}
    )
)
