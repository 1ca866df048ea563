"""DrivingStereo train/test sequences: sparse uint16 PNG disparity, d = v / 256 (half) or v / 128 (full)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import IMG_EXT, Record, Sample, StereoDataset, file_stem, kitti_calib_text, write_fake_image
from las2.data.readers.kitti import KITTI
from las2.data.readers.records import DatasetRecord, register_dataset

#: The ``drivingstereo-half`` encoding: the KITTI one, d = v / 256.
DRIVINGSTEREO_HALF = KITTI


#: The ``drivingstereo-full`` encoding: uint16 PNG, d = v / 128, v = 0 invalid (full resolution, weather split).
DRIVINGSTEREO_FULL = formats.scaled_uint16(128.0)


#: Sequence name of the fake layout.
FAKE_SEQUENCE = "2018-07-09-16-11-56"


def sequence_of(stem: str) -> str:
    """The sequence of a DrivingStereo frame stem ``<seq>_<timestamp>``."""
    return stem.split("_", 1)[0]


class DrivingStereoDataset(StereoDataset):
    """DrivingStereo train/test sequences. Sparse GT: half-res d = v / 256, full-res d = v / 128 (0 invalid).

    Args:
        split: ``train`` or ``test``.
        resolution: ``half`` (default, the training release) or ``full``.
        with_gt: read the disparity maps when present (stage 3 can use the pairs without them).
    """

    name = "drivingstereo"
    layout = """
<root>/<split>-left-image/[left-image-<res>-size/]<seq>/<seq>_<timestamp>.{jpg,png}
<root>/<split>-right-image/[right-image-<res>-size/]<seq>/<seq>_<timestamp>.{jpg,png}
<root>/<split>-disparity-map/[disparity-map-<res>-size/]<seq>/<seq>_<timestamp>.png   (optional)
<root>/calib*/.../<seq>.txt   (optional, KITTI-style; 'full' in the path for full resolution)
"""

    def __init__(
        self, root: str | os.PathLike, split: str = "train", resolution: str = "half", with_gt: bool = True, **kw
    ) -> None:
        if resolution not in ("half", "full"):
            raise ValueError(f"resolution must be 'half' or 'full', got {resolution!r}")
        self.split, self.resolution, self.with_gt = split, resolution, with_gt
        super().__init__(root, **kw)

    def _res_ok(self, rel: str) -> bool:
        full = "full-size" in rel or "full_size" in rel
        return full if self.resolution == "full" else not full

    def _by_stem(self, prefix: str, exts: tuple[str, ...]) -> dict[str, str]:
        out = {}
        for rel in self.index.under(prefix):
            if rel.lower().endswith(exts) and self._res_ok(rel):
                out[file_stem(rel)] = rel
        return out

    def _find_records(self) -> list[Record]:
        lefts = self._by_stem(f"{self.split}-left-image/", IMG_EXT)
        rights = self._by_stem(f"{self.split}-right-image/", IMG_EXT)
        disps = self._by_stem(f"{self.split}-disparity-map/", (".png",)) if self.with_gt else {}
        calibs: dict[str, str] = {}
        for rel in self.index.endswith(".txt"):
            low = rel.lower()
            if "calib" in low and ("full" in low) == (self.resolution == "full"):
                calibs.setdefault(file_stem(rel), rel)
        self._calib_files = calibs
        recs, missing = [], []
        for stem, rel in sorted(lefts.items()):
            if stem not in rights:
                missing.append(rel)
                continue
            seq = sequence_of(stem)
            recs.append(Record(stem, rel, rights[stem], disps.get(stem), scene=seq, extra={"seq": seq}))
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        enc = DRIVINGSTEREO_FULL if self.resolution == "full" else DRIVINGSTEREO_HALF
        return formats.read_encoded(self.path(rec.gt), enc)

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        rel = self._calib_files.get(rec.extra["seq"])
        return formats.read_kitti_calib(self.path(rel)) if rel else None


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    h, w = samples[0]["left"].shape[:2]
    for i, s in enumerate(samples):
        stem = f"{FAKE_SEQUENCE}_{FAKE_SEQUENCE}-{i:03d}"
        write_fake_image(root / "train-left-image" / FAKE_SEQUENCE / f"{stem}.jpg", s["left"])
        write_fake_image(root / "train-right-image" / FAKE_SEQUENCE / f"{stem}.jpg", s["right"])
        formats.write_encoded(root / "train-disparity-map" / FAKE_SEQUENCE / f"{stem}.png", s["disparity"],
                                DRIVINGSTEREO_HALF)  # fmt: skip
    calib = root / "half-image-calib" / f"{FAKE_SEQUENCE}.txt"
    calib.parent.mkdir(parents=True, exist_ok=True)
    calib.write_text(kitti_calib_text(100.0, w / 2, h / 2, 0.54))


register_dataset(
    DatasetRecord(
        "drivingstereo",
        DrivingStereoDataset,
        write_fake=write_fake,
        encodings={"drivingstereo-half": DRIVINGSTEREO_HALF, "drivingstereo-full": DRIVINGSTEREO_FULL},
    )
)
