"""CREStereo synthetic data: uint16 PNG disparity, d = v / 32, 0 invalid."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset

#: The ``crestereo`` encoding: uint16 PNG, d = v / 32, v = 0 invalid.
CRESTEREO = formats.scaled_uint16(32.0)


class CREStereoDataset(StereoDataset):
    """CREStereo synthetic data: ``*_left.disp.png`` uint16, d = v / 32.

    Args:
        subsets: optional subset folders to keep (``tree``, ``shapenet``, ``reflective``, ``hole``).
    """

    name = "crestereo"
    layout = """
<root>/{tree,shapenet,reflective,hole}/**/<id>_left.jpg, <id>_right.jpg, <id>_left.disp.png
"""

    def __init__(self, root: str | os.PathLike, subsets: Sequence[str] | None = None, **kw: Any) -> None:
        self.subsets = tuple(subsets) if subsets else None
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.jpg", "_left.png"):
            if self.subsets and not any(s in rel.split("/") for s in self.subsets):
                continue
            stem = rel[: rel.rfind("_left.")]
            right = stem + "_right" + os.path.splitext(rel)[1]
            gt = stem + "_left.disp.png"
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            recs.append(Record(stem, rel, right, gt, scene=rel.split("/")[0]))
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_encoded(self.path(rec.gt), CRESTEREO)


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    d = root / "tree"
    for i, s in enumerate(samples):
        uid = f"{i:04d}"
        write_fake_image(d / f"{uid}_left.jpg", s["left"])
        write_fake_image(d / f"{uid}_right.jpg", s["right"])
        formats.write_encoded(d / f"{uid}_left.disp.png", s["disparity"], CRESTEREO)
        formats.write_encoded(d / f"{uid}_right.disp.png", s["disparity_right"], CRESTEREO)


register_dataset(
    DatasetRecord("crestereo", CREStereoDataset, write_fake=write_fake, encodings={"crestereo": CRESTEREO})
)
