"""InStereo2K: uint16 PNG disparity, d = v / 100, 0 invalid."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset

#: The ``instereo2k`` encoding: uint16 PNG, d = v / 100, v = 0 invalid.
INSTEREO2K = formats.scaled_uint16(100.0)


class InStereo2KDataset(StereoDataset):
    """InStereo2K: ``left_disp.png`` uint16, d = v / 100 (0 invalid). ``split``: ``train``, ``test``, ``all``."""

    name = "instereo2k"
    layout = """
<root>/train/part{1..5}/<NNNNNN>/{left.png,right.png,left_disp.png}
<root>/test/<NNNNNN>/{left.png,right.png,left_disp.png}
"""

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("/left.png"):
            if self.split != "all" and rel.split("/")[0].lower() != self.split:
                continue
            d = rel[: -len("left.png")]
            right, gt = d + "right.png", d + "left_disp.png"
            if right not in idx:
                missing.append(rel)
                continue
            recs.append(
                Record(d.rstrip("/"), rel, right, gt if gt in idx else None, scene=os.path.dirname(d.rstrip("/")))
            )
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_encoded(self.path(rec.gt), INSTEREO2K)


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        d = root / "train" / "part1" / f"{i:06d}"
        write_fake_image(d / "left.png", s["left"])
        write_fake_image(d / "right.png", s["right"])
        formats.write_encoded(d / "left_disp.png", s["disparity"], INSTEREO2K)


register_dataset(
    DatasetRecord("instereo2k", InStereo2KDataset, write_fake=write_fake, encodings={"instereo2k": INSTEREO2K})
)
