"""FoundationStereo synthetic data (FSD): RGB8 PNG disparity, d = (R·255² + G·255 + B) / 1000."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, is_image, replace_last, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset
from las2.errors import DatasetError


def _read_fsd(path: formats.PathLike, **_: Any) -> tuple[np.ndarray, np.ndarray]:
    img = formats._open_pil(path)
    if img.mode not in ("RGB", "RGBA"):
        raise DatasetError(f"FSD disparity must be an 8-bit RGB PNG, got mode {img.mode!r}: {path}")
    rgb = np.asarray(img)[:, :, :3].astype(np.int64)
    v = rgb[:, :, 0] * 65025 + rgb[:, :, 1] * 255 + rgb[:, :, 2]
    disp = (v / 1000.0).astype(np.float32)
    return disp, disp > 0


def _write_fsd(path: formats.PathLike, disp: np.ndarray, valid: np.ndarray | None, **_: Any) -> None:
    from PIL import Image

    d = np.asarray(disp, dtype=np.float64)
    ok = formats.valid_or_positive(d, valid)
    v = np.zeros(d.shape, dtype=np.int64)
    v[ok] = np.clip(np.round(d[ok] * 1000.0), 1, 255 * 65025 + 254 * 255 + 254)
    rgb = np.stack([v // 65025, (v % 65025) // 255, v % 255], axis=-1).astype(np.uint8)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rgb).save(p)


#: The ``fsd`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
FSD = formats.Encoding(_read_fsd, _write_fsd)


class FSDDataset(StereoDataset):
    """FoundationStereo synthetic dataset (FSD): RGB-encoded disparity, d = (R·255² + G·255 + B) / 1000."""

    name = "fsd"
    layout = """
<root>/<scene>/dataset/data/left/rgb/<NNNN>.jpg
<root>/<scene>/dataset/data/right/rgb/<NNNN>.jpg
<root>/<scene>/dataset/data/left/disparity/<NNNN>.png
"""

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.files:
            if "/left/rgb/" not in f"/{rel}" or not is_image(rel):
                continue
            right = replace_last(rel, "left/rgb/", "right/rgb/")
            gt = strip_ext(replace_last(rel, "left/rgb/", "left/disparity/")) + ".png"
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            scene = rel.split("/dataset/data/")[0] if "/dataset/data/" in rel else os.path.dirname(rel)
            recs.append(Record(strip_ext(rel), rel, right, gt, scene=scene))
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_encoded(self.path(rec.gt), FSD)


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    d = root / "manipulation_v5_realistic_kitchen_2500_1" / "dataset" / "data"
    for i, s in enumerate(samples):
        write_fake_image(d / "left" / "rgb" / f"{i:04d}.jpg", s["left"])
        write_fake_image(d / "right" / "rgb" / f"{i:04d}.jpg", s["right"])
        formats.write_encoded(d / "left" / "disparity" / f"{i:04d}.png", s["disparity"], FSD)


register_dataset(DatasetRecord("fsd", FSDDataset, write_fake=write_fake, encodings={"fsd": FSD}))
