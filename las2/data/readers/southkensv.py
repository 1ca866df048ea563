"""SouthKensington stereo videos: pairs without ground truth, intrinsics from a per-sequence text file."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from las2.data.readers.base import Record, Sample, StereoDataset, is_image, replace_last, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset


class SouthKenSVDataset(StereoDataset):
    """SouthKensington stereo videos (no ground truth); intrinsics from the per-sequence ``.txt`` if found."""

    name = "southkensv"
    layout = """
<root>/{indoor,outdoor}/<sequence>/images/left/<frame>.png
<root>/{indoor,outdoor}/<sequence>/images/right/<frame>.png
<root>/{indoor,outdoor}/<sequence>/<camera>.txt   (optional: 'Intrinsic: [[...]]' block)
"""

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.files:
            if "/images/left/" not in f"/{rel}" or not is_image(rel):
                continue
            right = replace_last(rel, "images/left/", "images/right/")
            if right not in idx:
                missing.append(rel)
                continue
            seq = rel.rsplit("images/left/", 1)[0].rstrip("/")
            recs.append(Record(strip_ext(rel), rel, right, scene=seq))
        self._warn_incomplete(missing, "right image")
        return recs

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        seq = rec.scene
        if seq not in self._cache:
            k = None
            prefix = f"{seq}/" if seq else ""
            for rel in self.index.under(prefix):
                if rel.endswith(".txt") and rel.count("/") == prefix.count("/"):
                    k = _parse_intrinsic_block(self.path(rel))
                    if k is not None:
                        break
            self._cache[seq] = k
        k = self._cache[seq]
        return None if k is None else {"K": k}


def _parse_intrinsic_block(path: Path) -> np.ndarray | None:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return None
    m = re.search(r"Intrinsic\s*:\s*(\[\[.*?\]\])", text, flags=re.S | re.I)
    if not m:
        return None
    nums = re.findall(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?", m.group(1))
    if len(nums) != 9:
        return None
    return np.array([float(v) for v in nums]).reshape(3, 3)


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    h, w = samples[0]["left"].shape[:2]
    seq = root / "indoor" / "seq_0"
    for i, s in enumerate(samples):
        write_fake_image(seq / "images" / "left" / f"{i:06d}.png", s["left"])
        write_fake_image(seq / "images" / "right" / f"{i:06d}.png", s["right"])
    (seq / "camera.txt").write_text(
        f"Intrinsic: [[100.0, 0.0, {w / 2}],\n [0.0, 100.0, {h / 2}],\n [0.0, 0.0, 1.0]]\n"
        + "".join(f"Frame {i}: Pose: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n" for i in range(len(samples)))
    )


register_dataset(DatasetRecord("southkensv", SouthKenSVDataset, write_fake=write_fake))
