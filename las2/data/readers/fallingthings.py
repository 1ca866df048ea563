"""FallingThings (FAT): uint16 PNG depth in 0.1 mm; d = fx·B / depth, fx from ``_camera_settings.json``."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset
from las2.errors import DatasetError


def _read_fallingthings(path: formats.PathLike, fx: float | None = None, baseline: float = 0.06, **kw):
    fx = formats.need_param({"fx": fx}, "fx", "fallingthings")
    raw = formats.read_png_uint16(path).astype(np.float32)
    return formats.depth_to_disparity(raw * np.float32(1e-4), fx * baseline)


def _write_fallingthings(path, disp, valid, fx: float | None = None, baseline: float = 0.06, **_):
    fx = formats.need_param({"fx": fx}, "fx", "fallingthings")
    depth = formats.disparity_to_depth(disp, fx * baseline, formats.valid_or_positive(np.asarray(disp), valid))
    v = np.round(np.where(np.isfinite(depth), depth, 0) / 1e-4)
    ok = np.isfinite(depth) & (v <= 65535)  # deeper than 6.5535 m: written as invalid (0)
    raw = np.zeros(depth.shape, dtype=np.uint16)
    raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
    formats.write_png_uint16(path, raw)


#: The ``fallingthings`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
FALLINGTHINGS = formats.Encoding(_read_fallingthings, _write_fallingthings)


#: Camera of the fake layout: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERA: dict[str, float] = {"fx": 100.0, "baseline": 0.06}


class FallingThingsDataset(StereoDataset):
    """FallingThings (FAT): depth PNGs in 0.1 mm, d = fx·0.06 m / depth with fx from ``_camera_settings.json``.

    Args:
        subsets: ``"mixed"`` and/or ``"single"``.
        baseline: stereo baseline in metres (0.06 for FAT).
    """

    name = "fallingthings"
    layout = """
<root>/{mixed,single}/.../<NNNNNN>.left.jpg, <NNNNNN>.right.jpg, <NNNNNN>.left.depth.png
<root>/{mixed,single}/.../_camera_settings.json   (camera_settings[0].intrinsic_settings.fx)
(<root> may also be the folder that contains fat/)
"""

    def __init__(
        self, root: str | os.PathLike, subsets: Sequence[str] = ("mixed", "single"), baseline: float = 0.06, **kw
    ) -> None:
        self.subsets = tuple(subsets)
        self.baseline = float(baseline)
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith(".left.jpg", ".left.png"):
            parts = rel.split("/")
            if not any(s in parts for s in self.subsets):
                continue
            ext = os.path.splitext(rel)[1]
            stem = rel[: -len(".left" + ext)]
            right, gt = stem + ".right" + ext, stem + ".left.depth.png"
            cam = os.path.join(os.path.dirname(rel), "_camera_settings.json").replace(os.sep, "/")
            if right not in idx or gt not in idx or cam not in idx:
                missing.append(rel)
                continue
            recs.append(Record(stem, rel, right, gt, scene=os.path.dirname(rel), extra={"camera": cam}))
        self._warn_incomplete(missing, "right image, depth or _camera_settings.json")
        return recs

    def _fx(self, rec: Record) -> float:
        cam = rec.extra["camera"]
        if cam not in self._cache:
            data = formats.read_json(self.path(cam))
            try:
                self._cache[cam] = float(data["camera_settings"][0]["intrinsic_settings"]["fx"])
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise DatasetError(f"no camera_settings[0].intrinsic_settings.fx in {self.path(cam)}") from exc
        return self._cache[cam]

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_encoded(self.path(rec.gt), FALLINGTHINGS, fx=self._fx(rec), baseline=self.baseline)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": self._fx(rec), "baseline_m": self.baseline}


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    cam = FAKE_CAMERA
    d = root / "fat" / "mixed" / "kitchen_0"
    d.mkdir(parents=True, exist_ok=True)
    h, w = samples[0]["left"].shape[:2]
    settings = {"camera_settings": [{"name": "Left", "intrinsic_settings": {
        "fx": cam["fx"], "fy": cam["fx"], "cx": w / 2, "cy": h / 2, "s": 0}}]}  # fmt: skip
    (d / "_camera_settings.json").write_text(json.dumps(settings))
    for i, s in enumerate(samples):
        write_fake_image(d / f"{i:06d}.left.jpg", s["left"])
        write_fake_image(d / f"{i:06d}.right.jpg", s["right"])
        formats.write_encoded(d / f"{i:06d}.left.depth.png", s["disparity"], FALLINGTHINGS, **cam)


register_dataset(
    DatasetRecord(
        "fallingthings",
        FallingThingsDataset,
        write_fake=write_fake,
        fake_camera=FAKE_CAMERA,
        encodings={"fallingthings": FALLINGTHINGS},
    )
)
