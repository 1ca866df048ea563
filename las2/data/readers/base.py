"""What every dataset reader shares: :class:`Record`, the :class:`StereoDataset` base class, path helpers,
the PFM ground-truth reader of the PFM datasets and the helpers of the fake-layout writers.

A reader subclasses :class:`StereoDataset` and implements ``_find_records`` (list the pairs of its layout) and
``_read_gt`` (decode its disparity to pixels); ``_read_nonocc`` and ``_calib`` are optional.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from las2.data import formats
from las2.data.index import FileIndex
from las2.errors import DatasetError

log = logging.getLogger("las2.data")

Sample = dict[str, Any]


IMG_EXT = formats.IMAGE_SUFFIXES


@dataclass(slots=True)
class Record:
    """One pair on disk. Paths are relative to the dataset root (POSIX strings)."""

    name: str
    left: str
    right: str
    gt: str | None = None
    nonocc: str | None = None
    scene: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Failure:
    """A sample that could not be loaded (``on_error="skip"``)."""

    index: int
    name: str
    error: str


class StereoDataset:
    """Base class: finds :class:`Record` s under ``root`` and loads them as sample dicts.

    Args:
        root: dataset root (see each class's ``layout``).
        on_error: ``"raise"`` (default) or ``"skip"`` (replace a broken sample by the next good one and
            record it in ``failures``).
        max_disparity: if set, ground truth >= this value (px) is marked invalid (and set to 0).
        index_cache: cache the file listing on disk (see :class:`las2.data.index.FileIndex`).
        cache_dir: where the index cache lives (default ``$LAS2_CACHE_DIR/index`` or ``~/.cache/las2/index``).
        refresh_index: re-walk the tree even if a cached listing is valid.
    """

    name: ClassVar[str] = "dataset"
    layout: ClassVar[str] = ""

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        on_error: str = "raise",
        max_disparity: float | None = None,
        index_cache: bool = True,
        cache_dir: str | os.PathLike | None = None,
        refresh_index: bool = False,
    ) -> None:
        if on_error not in ("raise", "skip"):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.root = Path(root).expanduser()
        self.on_error = on_error
        self.max_disparity = max_disparity
        self.failures: list[Failure] = []
        self._index_opts = {"cache": index_cache, "cache_dir": cache_dir, "refresh": refresh_index}
        self._index: FileIndex | None = None
        self._cache: dict[str, Any] = {}
        if not self.root.is_dir():
            raise DatasetError(self._layout_message(f"{self.name}: dataset root not found: {self.root}"))
        self.records: list[Record] = self._find_records()
        if not self.records:
            raise DatasetError(self._layout_message(f"{self.name}: no samples found under {self.root}"))

    # -- to implement ----------------------------------------------------------------------------------------

    def _find_records(self) -> list[Record]:
        raise NotImplementedError

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        """Return (disparity px, valid) for a record with ``rec.gt`` set."""
        raise NotImplementedError

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        return None

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        return None

    # -- helpers -----------------------------------------------------------------------------------------------

    def _layout_message(self, first_line: str) -> str:
        return f"{first_line}\nExpected layout ({self.name}):\n{self.layout.strip(chr(10))}"

    @property
    def index(self) -> FileIndex:
        """Cached listing of all files under ``root``."""
        if self._index is None:
            self._index = FileIndex(self.root, **self._index_opts)
        return self._index

    def path(self, rel: str) -> Path:
        return self.root / rel

    def _warn_incomplete(self, missing: list[str], what: str) -> None:
        if missing:
            log.warning(
                "%s: skipped %d incomplete pair(s) under %s (missing %s), e.g. %s",
                self.name, len(missing), self.root, what, missing[0],
            )  # fmt: skip

    def __len__(self) -> int:
        return len(self.records)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, samples={len(self)})"

    # -- loading -----------------------------------------------------------------------------------------------

    def load(self, index: int) -> dict[str, Any]:
        """Load sample ``index`` (no ``on_error`` handling). Raises :class:`DatasetError` on bad files."""
        rec = self.records[index]
        lp, rp = self.path(rec.left), self.path(rec.right)
        left = formats.read_image(lp)
        right = formats.read_image(rp)
        if left.shape != right.shape:
            raise DatasetError(
                f"{self.name} sample {rec.name}: left/right size mismatch: {lp} is {left.shape[1]}x{left.shape[0]},"
                f" {rp} is {right.shape[1]}x{right.shape[0]}"
            )
        disp = valid = nonocc = None
        paths = {"left": str(lp), "right": str(rp)}
        if rec.gt is not None:
            gp = self.path(rec.gt)
            paths["disparity"] = str(gp)
            disp, valid = self._read_gt(rec)
            if disp.shape != left.shape[:2]:
                raise DatasetError(
                    f"{self.name} sample {rec.name}: ground truth {gp} is {disp.shape[1]}x{disp.shape[0]} but the"
                    f" images are {left.shape[1]}x{left.shape[0]}"
                )
            if not np.isfinite(disp).all():
                raise DatasetError(f"NaN/inf values in ground truth {gp}")
            if self.max_disparity is not None:
                valid = valid & (disp < self.max_disparity)
            disp = np.where(valid, disp, np.float32(0)).astype(np.float32)
            nonocc = self._read_nonocc(rec, valid)
            if rec.nonocc is not None:
                paths["nonocc"] = str(self.path(rec.nonocc))
            if nonocc is not None and nonocc.shape != valid.shape:
                raise DatasetError(f"{self.name} sample {rec.name}: mask {paths.get('nonocc')} has the wrong size")
        meta: dict[str, Any] = {
            "dataset": self.name,
            "name": rec.name,
            "scene": rec.scene,
            "index": index,
            "paths": paths,
        }
        calib = self._calib(rec)
        if calib is not None:
            meta["calib"] = calib
        return {"left": left, "right": right, "disparity": disp, "valid": valid, "nonocc": nonocc, "meta": meta}

    def __getitem__(self, index: int) -> dict[str, Any]:
        n = len(self.records)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for {self.name} with {n} samples")
        index %= n
        if self.on_error == "raise":
            return self.load(index)
        return self._load_skipping(index)

    def _load_skipping(self, index: int) -> dict[str, Any]:
        n = len(self.records)
        for step in range(min(n, 64)):
            j = (index + step) % n
            try:
                return self.load(j)
            except DatasetError as exc:
                self.failures.append(Failure(j, self.records[j].name, str(exc)))
                log.warning("%s: skipping sample %d (%s): %s", self.name, j, self.records[j].name, exc)
        raise DatasetError(f"{self.name}: 64 consecutive samples failed to load from index {index}; last: "
                           f"{self.failures[-1].error}")  # fmt: skip

    def verify(self, drop: bool = False) -> list[Failure]:
        """Load every sample once; return the failures. With ``drop=True`` remove broken records."""
        bad: list[Failure] = []
        keep: list[Record] = []
        for i, rec in enumerate(self.records):
            try:
                self.load(i)
                keep.append(rec)
            except DatasetError as exc:
                bad.append(Failure(i, rec.name, str(exc)))
        if drop:
            if not keep:
                raise DatasetError(f"{self.name}: every sample under {self.root} failed to load")
            self.records = keep
        return bad


def strip_ext(path: str) -> str:
    return os.path.splitext(path)[0]


def is_image(path: str) -> bool:
    return path.lower().endswith(IMG_EXT)


def file_stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


def replace_last(s: str, old: str, new: str) -> str:
    i = s.rfind(old)
    return s if i < 0 else s[:i] + new + s[i + len(old) :]


def read_pfm_gt(path: Path, dense: bool) -> tuple[np.ndarray, np.ndarray]:
    raw = formats.read_pfm(path)
    if raw.ndim == 3:
        raw = raw[:, :, 0]
    finite = np.isfinite(raw)
    if dense and not finite.all():
        raise DatasetError(f"NaN/inf values in ground truth {path} ({int((~finite).sum())} pixels)")
    if np.isnan(raw).any():
        raise DatasetError(f"NaN values in ground truth {path} (this format marks missing values with +inf)")
    return np.where(finite, raw, 0).astype(np.float32), finite


def find_child(root: Path, *names: str) -> Path | None:
    """First existing child of ``root`` among ``names`` (exact, then case-insensitive)."""
    for n in names:
        if (root / n).is_dir():
            return root / n
    try:
        children = {p.name.lower(): p for p in root.iterdir() if p.is_dir()}
    except OSError:
        return None
    for n in names:
        if n.lower() in children:
            return children[n.lower()]
    return None


class PfmCalibDataset(StereoDataset):
    """Shared reading for ETH3D and Middlebury: ``disp0GT.pfm`` (inf = no GT), ``mask0nocc.png`` (255 =
    non-occluded) and a ``calib.txt`` path in ``Record.extra["calib"]``."""

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return read_pfm_gt(self.path(rec.gt), dense=False)

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        if rec.nonocc is None:
            return None
        return (formats.read_mask_png(self.path(rec.nonocc)) == 255) & valid

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        c = rec.extra.get("calib")
        return formats.read_calib(self.path(c)) if c else None


# ----------------------------------------------------------------------------------------------------------
# Fake layouts (the per-dataset ``write_fake`` functions share these)
# ----------------------------------------------------------------------------------------------------------


def write_fake_image(path: Path, arr: np.ndarray) -> None:
    formats.write_image(path, arr)


def kitti_calib_text(fx: float, cx: float, cy: float, baseline: float) -> str:
    p2 = f"{fx} 0 {cx} 0 0 {fx} {cy} 0 0 0 1 0"
    p3 = f"{fx} 0 {cx} {-fx * baseline} 0 {fx} {cy} 0 0 0 1 0"
    return f"P_rect_02: {p2}\nP_rect_03: {p3}\nS_rect_02: 1 1\ncalib_time: 09-Jan-2012 13:57:47\n"


def sparse_valid(s: Sample, frac: float = 0.1) -> np.ndarray:
    """A deterministic ~``frac`` share of pixels without ground truth (to exercise +inf markers)."""
    rng = np.random.default_rng(int(s["meta"]["seed"]) & 0xFFFFFFFF)
    return s["valid"] & (rng.random(s["valid"].shape) >= frac)


def middlebury_calib(s: Sample) -> dict[str, Any]:
    h, w = s["left"].shape[:2]
    k = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    d = s["disparity"]
    return {"cam0": k, "cam1": k, "doffs": 0, "baseline": 100.0, "width": w, "height": h,
            "ndisp": int(np.ceil(s["meta"]["max_disparity"])), "isint": 0,
            "vmin": int(np.floor(d.min())), "vmax": int(np.ceil(d.max())), "dyavg": 0, "dymax": 0}  # fmt: skip


def nocc_mask(s: Sample, valid: np.ndarray) -> np.ndarray:
    return np.where(valid, np.where(s["nonocc"], 255, 128), 0).astype(np.uint8)
