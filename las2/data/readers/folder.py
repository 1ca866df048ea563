"""A folder of the user's own pairs, with or without ground truth (PFM, NPY or uint16 PNG)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import (
    PfmCalibDataset,
    Record,
    Sample,
    StereoDataset,
    file_stem,
    is_image,
    middlebury_calib,
    nocc_mask,
    read_pfm_gt,
    write_fake_image,
)
from las2.data.readers.records import DatasetRecord, register_dataset


class FolderDataset(StereoDataset):
    """A folder of the user's own pairs, with or without ground truth. Two layouts are recognised:

    * one folder per pair: ``<root>/<pair>/{im0,left}.<ext>`` and ``{im1,right}.<ext>``, optional ground truth
      ``disp0GT.pfm`` / ``disp0.pfm`` / ``disparity.{pfm,npy,png}``, optional ``mask0nocc.png`` (255 =
      non-occluded) and ``calib.txt``;
    * parallel folders: ``<root>/left/<name>.<ext>``, ``<root>/right/<name>.<ext>`` and optionally
      ``<root>/disparity/<name>.{pfm,npy,png}``;
    * suffixed files in any folder: ``<name>_left.<ext>`` + ``<name>_right.<ext>`` (or ``_L`` / ``_R``),
      optional ``<name>_disp.{pfm,npy,png}``.

    Ground truth in PFM/NPY is float px (non-finite or <= 0 = invalid for NPY, non-finite for PFM); PNG is
    uint16 / ``png_scale`` (256 = KITTI convention; 0 invalid). Without ground truth ``disparity`` is None.
    """

    name = "folder"
    layout = """
<root>/<pair>/im0.png, im1.png [, disp0GT.pfm, mask0nocc.png, calib.txt]   (or left.*, right.*)
or
<root>/left/<name>.png, <root>/right/<name>.png [, <root>/disparity/<name>.{pfm,npy,png}]
or
<root>/**/<name>_left.png, <name>_right.png [, <name>_disp.{pfm,npy,png}]   (or _L / _R)
"""
    _LEFT = ("im0", "left")
    _RIGHT = {"im0": "im1", "left": "right"}
    _GT = ("disp0GT.pfm", "disp0.pfm", "disparity.pfm", "disparity.npy", "disparity.png")

    def __init__(self, root: str | os.PathLike, png_scale: float = 256.0, **kw: Any) -> None:
        self.png_scale = float(png_scale)
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs: list[Record] = []
        missing: list[str] = []
        by_dir: dict[str, set[str]] = {}
        for rel in idx.files:
            d, _, f = rel.rpartition("/")
            by_dir.setdefault(d, set()).add(f)
        # parallel left/ right/ folders
        lefts = {file_stem(r): r for r in idx.under("left/") if is_image(r) and r.count("/") == 1}
        if lefts:
            rights = {file_stem(r): r for r in idx.under("right/") if is_image(r) and r.count("/") == 1}
            gts: dict[str, str] = {}
            for r in idx.under("disparity/"):
                if r.lower().endswith((".pfm", ".npy", ".png")) and r.count("/") == 1:
                    gts.setdefault(file_stem(r), r)
            for stem, rel in sorted(lefts.items()):
                if stem not in rights:
                    missing.append(rel)
                    continue
                recs.append(Record(stem, rel, rights[stem], gts.get(stem), scene=""))
        # one folder per pair
        for d, files in sorted(by_dir.items()):
            if d in ("left", "right", "disparity"):
                continue
            names = {os.path.splitext(f)[0]: f for f in sorted(files) if is_image(f)}
            prefix = f"{d}/" if d else ""
            for stem, f in names.items():
                for lsuf, rsuf in (("_left", "_right"), ("_L", "_R")):
                    if stem.endswith(lsuf) and stem[: -len(lsuf)] + rsuf in names:
                        base = stem[: -len(lsuf)]
                        gts = [prefix + base + e for e in ("_disp.pfm", "_disp.npy", "_disp.png") if base + e in files]
                        gt = gts[0] if gts else None
                        recs.append(Record(prefix + base, prefix + f, prefix + names[base + rsuf], gt, scene=d))
            for lkey in self._LEFT:
                if lkey in names and self._RIGHT[lkey] in names:
                    gt = next((prefix + g for g in self._GT if g in files), None)
                    mask = prefix + "mask0nocc.png" if "mask0nocc.png" in files else None
                    calib = prefix + "calib.txt" if "calib.txt" in files else None
                    recs.append(Record(d or self.root.name, prefix + names[lkey], prefix + names[self._RIGHT[lkey]],
                                       gt, mask, scene=d, extra={"calib": calib}))  # fmt: skip
                    break
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        gp = self.path(rec.gt)
        ext = gp.suffix.lower()
        if ext == ".pfm":
            return read_pfm_gt(gp, dense=False)
        if ext == ".npy":
            return formats.read_encoded(gp, formats.NPY_DISPARITY)
        raw = formats.read_png_uint16(gp)
        return raw.astype(np.float32) / np.float32(self.png_scale), raw > 0

    # the non-occlusion mask (PNG, 255 = non-occluded) and calib.txt are read as the Middlebury-style datasets do
    _read_nonocc = PfmCalibDataset._read_nonocc
    _calib = PfmCalibDataset._calib


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        d = root / f"pair_{i:03d}"
        write_fake_image(d / "im0.png", s["left"])
        write_fake_image(d / "im1.png", s["right"])
        formats.write_encoded(d / "disp0GT.pfm", s["disparity"], formats.PFM_DISPARITY, valid=s["valid"])
        write_fake_image(d / "mask0nocc.png", nocc_mask(s, s["valid"]))
        formats.write_calib(d / "calib.txt", middlebury_calib(s))


register_dataset(DatasetRecord("folder", FolderDataset, write_fake=write_fake))
