"""ETH3D low-res two-view: PFM disparity (+inf = no ground truth), non-occlusion mask, Middlebury-style calib."""

from __future__ import annotations

import os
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


class ETH3DDataset(PfmCalibDataset):
    """ETH3D low-res two-view: ``disp0GT.pfm`` (+inf = no GT), ``mask0nocc.png`` (255 = non-occluded).

    Args:
        split: ``training`` (with GT) or ``test`` (folder ``two_view_test`` or ``two_view_testing``).
    """

    name = "eth3d"
    layout = """
<root>/two_view_training/<scene>/{im0.png,im1.png,calib.txt}
<root>/two_view_training_gt/<scene>/{disp0GT.pfm,mask0nocc.png}
<root>/two_view_test/<scene>/{im0.png,im1.png,calib.txt}   (or two_view_testing)
"""

    def __init__(self, root: str | os.PathLike, split: str = "training", **kw: Any) -> None:
        if split not in ("training", "test"):
            raise ValueError(f"split must be 'training' or 'test', got {split!r}")
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        dirs = ["two_view_training"] if self.split == "training" else ["two_view_test", "two_view_testing"]
        recs, missing = [], []
        for d in dirs:
            for rel in idx.under(f"{d}/"):
                if not rel.endswith("/im0.png") or rel.count("/") != 2:
                    continue
                scene = rel.split("/")[1]
                right = f"{d}/{scene}/im1.png"
                if right not in idx:
                    missing.append(rel)
                    continue
                gt = f"two_view_training_gt/{scene}/disp0GT.pfm"
                mask = f"two_view_training_gt/{scene}/mask0nocc.png"
                calib = f"{d}/{scene}/calib.txt"
                has = self.split == "training"
                recs.append(Record(scene, rel, right, gt if has and gt in idx else None,
                                   mask if has and mask in idx else None, scene=scene,
                                   extra={"calib": calib if calib in idx else None}))  # fmt: skip
        self._warn_incomplete(missing, "im1.png")
        return recs


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        scene = f"scene_{i:02d}"
        d, g = root / "two_view_training" / scene, root / "two_view_training_gt" / scene
        write_fake_image(d / "im0.png", s["left"])
        write_fake_image(d / "im1.png", s["right"])
        formats.write_calib(d / "calib.txt", middlebury_calib(s))
        valid = sparse_valid(s)
        formats.write_encoded(g / "disp0GT.pfm", s["disparity"], formats.PFM_DISPARITY, valid=valid)
        write_fake_image(g / "mask0nocc.png", nocc_mask(s, valid))


register_dataset(DatasetRecord("eth3d", ETH3DDataset, write_fake=write_fake))
