"""Holopix50K: pairs without ground truth."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from las2.data.readers.base import Record, Sample, StereoDataset, replace_last, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset


class Holopix50KDataset(StereoDataset):
    """Holopix50K (no ground truth). ``split``: ``train``, ``val``, ``test`` or ``all``."""

    name = "holopix50k"
    layout = """
<root>/{train,val,test}/left/<id>_left.jpg
<root>/{train,val,test}/right/<id>_right.jpg
"""

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.jpg", "_left.png"):
            if "left/" not in rel:
                continue
            parts = rel.split("/")
            if self.split != "all" and (len(parts) < 3 or parts[-3].lower() != self.split):
                continue
            right = replace_last(replace_last(rel, "left/", "right/"), "_left.", "_right.")
            if right not in idx:
                missing.append(rel)
                continue
            recs.append(Record(strip_ext(rel), rel, right, scene=parts[-3] if len(parts) >= 3 else ""))
        self._warn_incomplete(missing, "right image")
        return recs


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        write_fake_image(root / "train" / "left" / f"{i:06d}_left.jpg", s["left"])
        write_fake_image(root / "train" / "right" / f"{i:06d}_right.jpg", s["right"])


register_dataset(DatasetRecord("holopix50k", Holopix50KDataset, write_fake=write_fake))
