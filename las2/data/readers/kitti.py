"""KITTI 2012 and 2015 stereo: uint16 PNG disparity, d = v / 256, 0 invalid; KITTI calibration files."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, kitti_calib_text, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset

#: The ``kitti`` encoding: uint16 PNG, d = v / 256, v = 0 invalid (also DrivingStereo half resolution).
KITTI = formats.scaled_uint16(256.0)


class KITTIStereoDataset(StereoDataset):
    """Shared reading of KITTI 2012/2015: ``<split>/<left>/<NNNNNN>_10.png`` pairs, occluded and
    non-occluded uint16 ground truth, optional KITTI calibration file."""

    _left: ClassVar[str]
    _right: ClassVar[str]
    _occ: ClassVar[str]
    _noc: ClassVar[str]
    _calib_dir: ClassVar[str]

    def __init__(self, root: str | os.PathLike, split: str = "training", **kw: Any) -> None:
        if split not in ("training", "testing"):
            raise ValueError(f"split must be 'training' or 'testing', got {split!r}")
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        base = f"{self.split}/"
        recs, missing = [], []
        for rel in idx.under(f"{base}{self._left}/"):
            name = os.path.basename(rel)
            if not name.endswith("_10.png"):
                continue
            right = f"{base}{self._right}/{name}"
            if right not in idx:
                missing.append(rel)
                continue
            gt = f"{base}{self._occ}/{name}"
            noc = f"{base}{self._noc}/{name}"
            calib = f"{base}{self._calib_dir}/{name[: -len('_10.png')]}.txt"
            extra = {"calib": calib if calib in idx else None}
            recs.append(Record(strip_ext(name), rel, right, gt if gt in idx else None, noc if noc in idx else None,
                               extra=extra))  # fmt: skip
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_encoded(self.path(rec.gt), KITTI)

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        if rec.nonocc is None:
            return None
        _, noc = formats.read_encoded(self.path(rec.nonocc), KITTI)
        return noc & valid if noc.shape == valid.shape else noc

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        c = rec.extra.get("calib")
        return formats.read_kitti_calib(self.path(c)) if c else None


class KITTI2012Dataset(KITTIStereoDataset):
    """KITTI 2012 stereo: GT ``disp_occ`` (valid), ``disp_noc`` (non-occluded), uint16 / 256.

    Args:
        split: ``training`` or ``testing``.
        colored: use ``colored_0/1`` (True) or the grayscale ``image_0/1`` (False); None (default) picks the
            colour images when ``colored_0`` exists.
    """

    name = "kitti2012"
    layout = """
<root>/training/{colored_0,colored_1}/<NNNNNN>_10.png   (or image_0/image_1 with colored=False)
<root>/training/{disp_occ,disp_noc}/<NNNNNN>_10.png
<root>/training/calib/<NNNNNN>.txt   (optional)
"""
    _occ, _noc, _calib_dir = "disp_occ", "disp_noc", "calib"

    def __init__(
        self, root: str | os.PathLike, split: str = "training", colored: bool | None = None, **kw: Any
    ) -> None:
        if colored is None:
            colored = (Path(root).expanduser() / split / "colored_0").is_dir() or not (
                Path(root).expanduser() / split / "image_0"
            ).is_dir()
        self._left, self._right = ("colored_0", "colored_1") if colored else ("image_0", "image_1")
        super().__init__(root, split, **kw)


class KITTI2015Dataset(KITTIStereoDataset):
    """KITTI 2015 stereo: GT ``disp_occ_0`` (valid), ``disp_noc_0`` (non-occluded), uint16 / 256."""

    name = "kitti2015"
    layout = """
<root>/training/{image_2,image_3}/<NNNNNN>_10.png
<root>/training/{disp_occ_0,disp_noc_0}/<NNNNNN>_10.png
<root>/training/calib_cam_to_cam/<NNNNNN>.txt   (optional, from the separate calibration archive)
"""
    _left, _right, _occ, _noc, _calib_dir = "image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam"


def _write_fake_kitti(root: Path, samples: list[Sample], left: str, right: str, occ: str, noc: str, calib: str) -> None:
    h, w = samples[0]["left"].shape[:2]
    t = root / "training"
    for i, s in enumerate(samples):
        name = f"{i:06d}_10.png"
        write_fake_image(t / left / name, s["left"])
        write_fake_image(t / right / name, s["right"])
        formats.write_encoded(t / occ / name, s["disparity"], KITTI, valid=s["valid"])
        formats.write_encoded(t / noc / name, s["disparity"], KITTI, valid=s["valid"] & s["nonocc"])
        cp = t / calib / f"{i:06d}.txt"
        cp.parent.mkdir(parents=True, exist_ok=True)
        cp.write_text(kitti_calib_text(100.0, w / 2, h / 2, 0.54))


def write_fake_2012(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` under ``root`` in the KITTI 2012 layout."""
    _write_fake_kitti(root, samples, "colored_0", "colored_1", "disp_occ", "disp_noc", "calib")


def write_fake_2015(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` under ``root`` in the KITTI 2015 layout."""
    _write_fake_kitti(root, samples, "image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam")


register_dataset(DatasetRecord("kitti2012", KITTI2012Dataset, write_fake=write_fake_2012, encodings={"kitti": KITTI}))
register_dataset(DatasetRecord("kitti2015", KITTI2015Dataset, write_fake=write_fake_2015))
