"""TartanAir: float ``.npy`` depth in metres, d = fx·B / depth."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, replace_last, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset
from las2.errors import DatasetError


def _read_tartanair(path: formats.PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "tartanair")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "tartanair")
    depth = formats.read_npy(path)
    formats.check_single_channel(depth, path, "TartanAir depth")
    return formats.depth_to_disparity(depth, fx * baseline)


def _write_tartanair(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "tartanair")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "tartanair")
    depth = formats.disparity_to_depth(disp, fx * baseline, formats.valid_or_positive(np.asarray(disp), valid))
    depth[~np.isfinite(depth)] = 1e4  # TartanAir stores sky as a very large finite depth
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.save(path, depth.astype(np.float32))


#: The ``tartanair`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
TARTANAIR = formats.Encoding(_read_tartanair, _write_tartanair)


#: Camera of the fake layout: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERA: dict[str, float] = {"fx": 320.0, "baseline": 0.25}


#: TartanAir camera (datasets.md §1.6): fx = fy = 320 px at 640×480, baseline 0.25 m.
TARTANAIR_FOCAL_PX = 320.0


TARTANAIR_BASELINE_M = 0.25


class TartanAirDataset(StereoDataset):
    """TartanAir: depth ``.npy`` in metres, d = fx·B / depth (fx = 320 px, B = 0.25 m)."""

    name = "tartanair"
    layout = """
<root>/<ENV>/{Easy,Hard}/P<NNN>/image_left/<NNNNNN>_left.png
<root>/<ENV>/{Easy,Hard}/P<NNN>/image_right/<NNNNNN>_right.png
<root>/<ENV>/{Easy,Hard}/P<NNN>/depth_left/<NNNNNN>_left_depth.npy
"""

    def __init__(
        self,
        root: str | os.PathLike,
        focal_px: float = TARTANAIR_FOCAL_PX,
        baseline_m: float = TARTANAIR_BASELINE_M,
        **kw: Any,
    ) -> None:
        self.focal_px, self.baseline_m = float(focal_px), float(baseline_m)
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.png"):
            if "image_left/" not in rel:
                continue
            right = replace_last(replace_last(rel, "image_left/", "image_right/"), "_left.png", "_right.png")
            gt = replace_last(replace_last(rel, "image_left/", "depth_left/"), "_left.png", "_left_depth.npy")
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            scene = rel.rsplit("/image_left/", 1)[0]
            recs.append(Record(strip_ext(rel), rel, right, gt, scene=scene))
        self._warn_incomplete(missing, "right image or depth")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        gp = self.path(rec.gt)
        depth = formats.read_npy(gp)
        if depth.ndim != 2:
            raise DatasetError(f"TartanAir depth must be H×W, got shape {depth.shape}: {gp}")
        if np.isnan(depth).any():
            raise DatasetError(f"NaN values in ground truth {gp}")
        return formats.depth_to_disparity(depth, self.focal_px * self.baseline_m)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": self.focal_px, "baseline_m": self.baseline_m}


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    cam = FAKE_CAMERA
    d = root / "abandonedfactory" / "Easy" / "P000"
    for i, s in enumerate(samples):
        write_fake_image(d / "image_left" / f"{i:06d}_left.png", s["left"])
        write_fake_image(d / "image_right" / f"{i:06d}_right.png", s["right"])
        formats.write_encoded(d / "depth_left" / f"{i:06d}_left_depth.npy", s["disparity"], TARTANAIR, **cam)


register_dataset(
    DatasetRecord(
        "tartanair",
        TartanAirDataset,
        write_fake=write_fake,
        fake_camera=FAKE_CAMERA,
        encodings={"tartanair": TARTANAIR},
    )
)
