"""Flickr1024: pairs without ground truth."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

from las2.data.readers.base import Record, Sample, StereoDataset, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset


class Flickr1024Dataset(StereoDataset):
    """Flickr1024 (no ground truth). ``split``: ``train``, ``validation``, ``test`` or ``all``."""

    name = "flickr1024"
    layout = """
<root>/{Train,Validation,Test}/<NNNN>_L.png, <NNNN>_R.png
"""
    _SPLITS: ClassVar[dict[str, str]] = {"train": "Train", "validation": "Validation", "val": "Validation",
                                         "test": "Test"}  # fmt: skip

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        if split != "all" and split.lower() not in self._SPLITS:
            raise ValueError(f"split must be one of {sorted(self._SPLITS)} or 'all', got {split!r}")
        self.split = split.lower()
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        want = None if self.split == "all" else self._SPLITS[self.split].lower()
        recs, missing = [], []
        for rel in idx.endswith("_L.png", "_L.jpg"):
            parts = rel.split("/")
            if want is not None and want not in (p.lower() for p in parts[:-1]):
                continue
            right = rel[: -len("_L.png")] + "_R" + rel[-4:]
            if right not in idx:
                missing.append(rel)
                continue
            recs.append(Record(rel[: -len("_L.png")], rel, right, scene=os.path.dirname(rel)))
        self._warn_incomplete(missing, "right image")
        return recs


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        write_fake_image(root / "Train" / f"{i + 1:04d}_L.png", s["left"])
        write_fake_image(root / "Train" / f"{i + 1:04d}_R.png", s["right"])


register_dataset(DatasetRecord("flickr1024", Flickr1024Dataset, write_fake=write_fake))
