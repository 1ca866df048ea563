"""SceneFlow (FlyingThings3D, Monkaa, Driving): dense PFM disparity."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from las2.data import formats
from las2.data.readers.base import (
    Record,
    Sample,
    StereoDataset,
    find_child,
    is_image,
    read_pfm_gt,
    replace_last,
    strip_ext,
    write_fake_image,
)
from las2.data.readers.records import DatasetRecord, register_dataset


class SceneFlowDataset(StereoDataset):
    """SceneFlow: FlyingThings3D, Driving and Monkaa, clean and/or final pass, dense PFM ground truth.

    Args:
        subsets: any of ``"flyingthings3d"``, ``"monkaa"``, ``"driving"``.
        passes: ``"clean"``, ``"final"``, or both as a tuple.
        split: ``"train"`` or ``"test"`` (FlyingThings3D TEST; Monkaa and Driving have no test split and
            belong to ``"train"``), or ``"all"``.
    """

    name = "sceneflow"
    layout = """
<root>/FlyingThings3D/{frames_cleanpass,frames_finalpass}/{TRAIN,TEST}/{A,B,C}/<seq>/{left,right}/<frame>.png
<root>/FlyingThings3D/disparity/{TRAIN,TEST}/{A,B,C}/<seq>/{left,right}/<frame>.pfm
<root>/Monkaa/{frames_cleanpass,frames_finalpass,disparity}/<scene>/{left,right}/<frame>.{png,pfm}
<root>/Driving/{frames_cleanpass,frames_finalpass,disparity}/<focal>/<direction>/<speed>/{left,right}/<frame>.{png,pfm}
(or one merged tree: <root>/{frames_cleanpass,frames_finalpass,disparity}/TRAIN/...; WebP frames also accepted)
"""
    _SUBSETS: ClassVar[dict[str, str]] = {"flyingthings3d": "FlyingThings3D", "monkaa": "Monkaa", "driving": "Driving"}

    def __init__(
        self,
        root: str | os.PathLike,
        subsets: Sequence[str] = ("flyingthings3d", "monkaa", "driving"),
        passes: str | Sequence[str] = "clean",
        split: str = "train",
        **kw: Any,
    ) -> None:
        self.subsets = tuple(s.lower() for s in subsets)
        unknown = set(self.subsets) - set(self._SUBSETS)
        if unknown:
            raise ValueError(f"unknown SceneFlow subsets {sorted(unknown)}; choose from {sorted(self._SUBSETS)}")
        self.passes = (passes,) if isinstance(passes, str) else tuple(passes)
        if set(self.passes) - {"clean", "final"}:
            raise ValueError(f"passes must be 'clean' and/or 'final', got {self.passes}")
        if split not in ("train", "test", "all"):
            raise ValueError(f"split must be 'train', 'test' or 'all', got {split!r}")
        self.split = split
        super().__init__(root, **kw)

    def _trees(self) -> list[tuple[str, str]]:
        """(subset key, relative tree prefix) pairs present under root."""
        trees = []
        for key in self.subsets:
            d = find_child(self.root, self._SUBSETS[key])
            if d is not None:
                trees.append((key, d.name + "/"))
        if not trees and any((self.root / f"frames_{p}pass").is_dir() for p in ("clean", "final")):
            trees.append(("merged", ""))
        return trees

    def _find_records(self) -> list[Record]:
        recs: list[Record] = []
        missing: list[str] = []
        idx = self.index
        for key, prefix in self._trees():
            for p in self.passes:
                for pass_dir in (f"frames_{p}pass/", f"frames_{p}pass_webp/"):
                    base = prefix + pass_dir
                    for rel in idx.under(base):
                        if "/left/" not in rel or not is_image(rel):
                            continue
                        inner = rel[len(base) :]
                        top = inner.split("/", 1)[0]
                        has_split = top in ("TRAIN", "TEST")
                        in_split = top.lower() if has_split else "train"
                        if self.split != "all" and in_split != self.split:
                            continue
                        right = replace_last(rel, "/left/", "/right/")
                        gt = prefix + "disparity/" + strip_ext(inner) + ".pfm"
                        if right not in idx or gt not in idx:
                            missing.append(rel)
                            continue
                        name = strip_ext(rel)
                        scene = os.path.dirname(os.path.dirname(inner))
                        recs.append(Record(name, rel, right, gt, scene=f"{key}/{scene}",
                                           extra={"gt_right": replace_last(gt, "/left/", "/right/")}))  # fmt: skip
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        disp, valid = read_pfm_gt(self.path(rec.gt), dense=True)
        return np.abs(disp), valid


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    for i, s in enumerate(samples):
        for pass_dir in ("frames_cleanpass", "frames_finalpass"):
            base = root / "FlyingThings3D" / pass_dir / "TRAIN" / "A" / "0000"
            write_fake_image(base / "left" / f"{i:04d}.png", s["left"])
            write_fake_image(base / "right" / f"{i:04d}.png", s["right"])
        gt = root / "FlyingThings3D" / "disparity" / "TRAIN" / "A" / "0000"
        formats.write_pfm(gt / "left" / f"{i:04d}.pfm", s["disparity"])
        formats.write_pfm(gt / "right" / f"{i:04d}.pfm", s["disparity_right"])


register_dataset(DatasetRecord("sceneflow", SceneFlowDataset, write_fake=write_fake))
