"""DrivingStereo weather evaluation split: full-res d = v / 128, half-res d = v / 256."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, file_stem, is_image, write_fake_image
from las2.data.readers.drivingstereo import DRIVINGSTEREO_FULL, DRIVINGSTEREO_HALF, FAKE_SEQUENCE
from las2.data.readers.records import DatasetRecord, register_dataset


class DrivingStereoWeatherDataset(StereoDataset):
    """DrivingStereo weather evaluation split (4 × 500 frames); full-res GT d = v / 128, half-res v / 256.

    Args:
        weathers: subset of ``sunny``, ``cloudy``, ``foggy``, ``rainy``.
        resolution: ``full`` (default, the LAS2 protocol) or ``half``.
    """

    name = "drivingstereo-weather"
    layout = """
<root>/<weather>/[<weather>/]left-image-full-size/<seq>_<timestamp>.png
<root>/<weather>/[<weather>/]right-image-full-size/<seq>_<timestamp>.png
<root>/<weather>/[<weather>/]disparity-map-full-size/<seq>_<timestamp>.png
(weather: sunny, cloudy, foggy, rainy; half-size folders with resolution='half')
"""

    def __init__(
        self,
        root: str | os.PathLike,
        weathers: Sequence[str] = ("sunny", "cloudy", "foggy", "rainy"),
        resolution: str = "full",
        **kw: Any,
    ) -> None:
        if resolution not in ("full", "half"):
            raise ValueError(f"resolution must be 'full' or 'half', got {resolution!r}")
        self.weathers, self.resolution = tuple(weathers), resolution
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        res = self.resolution
        recs, missing = [], []
        for weather in self.weathers:
            found: dict[str, dict[str, str]] = {}
            for rel in idx.under(f"{weather}/"):
                parts = rel.split("/")
                if len(parts) < 3 or not is_image(rel):
                    continue
                folder = parts[-2]
                for kind in ("left-image", "right-image", "disparity-map"):
                    if folder == f"{kind}-{res}-size":
                        found.setdefault(kind, {})[file_stem(rel)] = rel
            lefts = found.get("left-image", {})
            rights = found.get("right-image", {})
            disps = found.get("disparity-map", {})
            for stem, rel in sorted(lefts.items()):
                if stem not in rights:
                    missing.append(rel)
                    continue
                recs.append(Record(f"{weather}/{stem}", rel, rights[stem], disps.get(stem), scene=weather))
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        enc = DRIVINGSTEREO_FULL if self.resolution == "full" else DRIVINGSTEREO_HALF
        return formats.read_encoded(self.path(rec.gt), enc)


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    d = root / "sunny" / "sunny"  # the archives often unzip one level deeper
    for i, s in enumerate(samples):
        stem = f"{FAKE_SEQUENCE}_{FAKE_SEQUENCE}-{i:03d}"
        write_fake_image(d / "left-image-full-size" / f"{stem}.png", s["left"])
        write_fake_image(d / "right-image-full-size" / f"{stem}.png", s["right"])
        formats.write_encoded(d / "disparity-map-full-size" / f"{stem}.png", s["disparity"], DRIVINGSTEREO_FULL)


register_dataset(DatasetRecord("drivingstereo-weather", DrivingStereoWeatherDataset, write_fake=write_fake))
