"""Middlebury 2014 (MiddEval3) at F, H or Q resolution: PFM disparity, non-occlusion mask, calib."""

from __future__ import annotations

import os
from functools import partial
from pathlib import Path
from typing import Any

from las2.data import formats
from las2.data.readers.base import (
    PfmCalibDataset,
    Record,
    Sample,
    middlebury_calib,
    nocc_mask,
    sparse_valid,
    write_fake_image,
)
from las2.data.readers.records import DatasetRecord, register_dataset


class MiddleburyDataset(PfmCalibDataset):
    """Middlebury 2014 (MiddEval3) at F, H or Q resolution: ``disp0GT.pfm`` (+inf = no GT),
    ``mask0nocc.png`` (255 non-occluded, 128 occluded, 0 no GT), ``calib.txt`` in ``meta["calib"]``.

    Args:
        resolution: ``"F"``, ``"H"`` or ``"Q"``.
        split: ``training`` (with GT) or ``test``.
    """

    name = "middlebury"
    layout = """
<root>/training{F,H,Q}/<scene>/{im0.png,im1.png,calib.txt,disp0GT.pfm,mask0nocc.png}
<root>/test{F,H,Q}/<scene>/{im0.png,im1.png,calib.txt}
(<root> is the MiddEval3 folder or the folder that contains it)
"""

    def __init__(self, root: str | os.PathLike, resolution: str = "H", split: str = "training", **kw: Any) -> None:
        resolution = resolution.upper()
        if resolution not in ("F", "H", "Q"):
            raise ValueError(f"resolution must be 'F', 'H' or 'Q', got {resolution!r}")
        if split not in ("training", "test"):
            raise ValueError(f"split must be 'training' or 'test', got {split!r}")
        self.resolution, self.split = resolution, split
        self.name = f"middlebury-{resolution.lower()}"
        root = Path(root).expanduser()
        if not (root / f"{split}{resolution}").is_dir() and (root / "MiddEval3").is_dir():
            root = root / "MiddEval3"
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        base = f"{self.split}{self.resolution}/"
        recs, missing = [], []
        for rel in idx.under(base):
            if not rel.endswith("/im0.png") or rel.count("/") != 2:
                continue
            scene = rel.split("/")[1]
            d = f"{base}{scene}/"
            if d + "im1.png" not in idx:
                missing.append(rel)
                continue
            gt, mask, calib = d + "disp0GT.pfm", d + "mask0nocc.png", d + "calib.txt"
            recs.append(Record(scene, rel, d + "im1.png", gt if gt in idx else None, mask if mask in idx else None,
                               scene=scene, extra={"calib": calib if calib in idx else None}))  # fmt: skip
        self._warn_incomplete(missing, "im1.png")
        return recs


def write_fake(root: Path, samples: list[Sample], resolution: str = "H") -> None:
    """Write ``samples`` under ``root`` in the MiddEval3 layout at ``resolution`` (F, H or Q)."""
    for i, s in enumerate(samples):
        d = root / "MiddEval3" / f"training{resolution}" / f"Scene{i:02d}"
        write_fake_image(d / "im0.png", s["left"])
        write_fake_image(d / "im1.png", s["right"])
        formats.write_calib(d / "calib.txt", middlebury_calib(s))
        valid = sparse_valid(s)
        formats.write_encoded(d / "disp0GT.pfm", s["disparity"], formats.PFM_DISPARITY, valid=valid)
        write_fake_image(d / "mask0nocc.png", nocc_mask(s, valid))


register_dataset(DatasetRecord("middlebury", MiddleburyDataset, write_fake=partial(write_fake, resolution="H")))
register_dataset(
    DatasetRecord(
        "middlebury-f",
        MiddleburyDataset,
        {"resolution": "F"},
        write_fake=partial(write_fake, resolution="F"),
    )
)
register_dataset(
    DatasetRecord(
        "middlebury-h",
        MiddleburyDataset,
        {"resolution": "H"},
        write_fake=partial(write_fake, resolution="H"),
    )
)
register_dataset(
    DatasetRecord(
        "middlebury-q",
        MiddleburyDataset,
        {"resolution": "Q"},
        write_fake=partial(write_fake, resolution="Q"),
    )
)
