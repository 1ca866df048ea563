"""Stereo datasets in their official on-disk layouts, plus a generic folder-of-pairs dataset.

Every dataset is a map-style dataset (``len(ds)``, ``ds[i]``; usable with ``torch.utils.data.DataLoader``)
whose items are sample dicts::

    left, right   uint8 H×W×3 RGB (grayscale tiled, alpha dropped)
    disparity     float32 H×W, left-view disparity in px, 0 where invalid; None without ground truth
    valid         bool H×W (ground truth present), or None
    nonocc        bool H×W (non-occluded pixels) where the dataset provides it, else None
    meta          dict: dataset, name (stable, unique within the dataset), scene, index, paths, calib (if any)

Create datasets by name with :func:`build_dataset` (``list_datasets()`` lists the names); layouts, encodings
and masks follow ``shared/docs/datasets.md``. File listing goes through :class:`las2.data.index.FileIndex`
(cached), so building a dataset over a million files takes seconds, not minutes.

Bad input: a missing root or a root without samples raises :class:`DatasetError` showing the expected layout;
an unreadable, truncated or size-mismatched file, or NaN/inf where the format has no invalid marker, raises
:class:`DatasetError` naming the file; with ``on_error="skip"`` such samples are replaced by the next good one
and counted in ``ds.failures`` (per process: each loader worker counts its own).
"""

from __future__ import annotations

import gzip
import json
import logging
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from las2.data import formats
from las2.data.index import FileIndex
from las2.errors import DatasetError

__all__ = [
    "Record",
    "StereoDataset",
    "build_dataset",
    "list_datasets",
    "dataset_layout",
    "SceneFlowDataset",
    "FallingThingsDataset",
    "FSDDataset",
    "CREStereoDataset",
    "VKITTI2Dataset",
    "TartanAirDataset",
    "DynamicReplicaDataset",
    "Flickr1024Dataset",
    "InStereo2KDataset",
    "Holopix50KDataset",
    "DrivingStereoDataset",
    "SouthKenSVDataset",
    "UASOLDataset",
    "KITTI2012Dataset",
    "KITTI2015Dataset",
    "ETH3DDataset",
    "MiddleburyDataset",
    "DrivingStereoWeatherDataset",
    "FolderDataset",
]

log = logging.getLogger("las2.data")

_IMG_EXT = formats.IMAGE_SUFFIXES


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
        transform: optional ``transform(sample, rng) -> sample`` (e.g. ``StereoAugmentation``); ``rng`` is a
            ``numpy.random.Generator`` seeded with ``(seed, epoch, index)``.
        seed: seed of the augmentation stream.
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
        transform: Callable[[dict[str, Any], np.random.Generator], dict[str, Any]] | None = None,
        seed: int = 0,
        on_error: str = "raise",
        max_disparity: float | None = None,
        index_cache: bool = True,
        cache_dir: str | os.PathLike | None = None,
        refresh_index: bool = False,
    ) -> None:
        if on_error not in ("raise", "skip"):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.root = Path(root).expanduser()
        self.transform = transform
        self.seed = int(seed)
        self.epoch = 0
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

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation stream of an epoch (call before creating the loader iterator)."""
        self.epoch = int(epoch)

    # -- loading -----------------------------------------------------------------------------------------------

    def load(self, index: int) -> dict[str, Any]:
        """Load sample ``index`` without transform. Raises :class:`DatasetError` on bad files."""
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
            sample = self.load(index)
        else:
            sample = self._load_skipping(index)
        if self.transform is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            sample = self.transform(sample, rng)
        return sample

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


# ----------------------------------------------------------------------------------------------------------
# helpers shared by several datasets
# ----------------------------------------------------------------------------------------------------------


def _strip_ext(path: str) -> str:
    return os.path.splitext(path)[0]


def _is_image(path: str) -> bool:
    return path.lower().endswith(_IMG_EXT)


def _stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


def _replace_last(s: str, old: str, new: str) -> str:
    i = s.rfind(old)
    return s if i < 0 else s[:i] + new + s[i + len(old) :]


def _read_pfm_gt(path: Path, dense: bool) -> tuple[np.ndarray, np.ndarray]:
    raw = formats.read_pfm(path)
    if raw.ndim == 3:
        raw = raw[:, :, 0]
    finite = np.isfinite(raw)
    if dense and not finite.all():
        raise DatasetError(f"NaN/inf values in ground truth {path} ({int((~finite).sum())} pixels)")
    if np.isnan(raw).any():
        raise DatasetError(f"NaN values in ground truth {path} (this format marks missing values with +inf)")
    return np.where(finite, raw, 0).astype(np.float32), finite


def _find_child(root: Path, *names: str) -> Path | None:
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


# ----------------------------------------------------------------------------------------------------------
# Stage 1: synthetic training data
# ----------------------------------------------------------------------------------------------------------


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
            d = _find_child(self.root, self._SUBSETS[key])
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
                        if "/left/" not in rel or not _is_image(rel):
                            continue
                        inner = rel[len(base) :]
                        top = inner.split("/", 1)[0]
                        has_split = top in ("TRAIN", "TEST")
                        in_split = top.lower() if has_split else "train"
                        if self.split != "all" and in_split != self.split:
                            continue
                        right = _replace_last(rel, "/left/", "/right/")
                        gt = prefix + "disparity/" + _strip_ext(inner) + ".pfm"
                        if right not in idx or gt not in idx:
                            missing.append(rel)
                            continue
                        name = _strip_ext(rel)
                        scene = os.path.dirname(os.path.dirname(inner))
                        recs.append(Record(name, rel, right, gt, scene=f"{key}/{scene}",
                                           extra={"gt_right": _replace_last(gt, "/left/", "/right/")}))  # fmt: skip
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        disp, valid = _read_pfm_gt(self.path(rec.gt), dense=True)
        return np.abs(disp), valid


class FallingThingsDataset(StereoDataset):
    """FallingThings (FAT): depth PNGs in 0.1 mm, d = fx·0.06 m / depth with fx from ``_camera_settings.json``.

    Args:
        subsets: ``"mixed"`` and/or ``"single"``.
        baseline: stereo baseline in metres (0.06 for FAT).
    """

    name = "fallingthings"
    layout = """
<root>/{mixed,single}/.../<NNNNNN>.left.jpg, <NNNNNN>.right.jpg, <NNNNNN>.left.depth.png
<root>/{mixed,single}/.../_camera_settings.json   (camera_settings[0].intrinsic_settings.fx)
(<root> may also be the folder that contains fat/)
"""

    def __init__(
        self, root: str | os.PathLike, subsets: Sequence[str] = ("mixed", "single"), baseline: float = 0.06, **kw
    ) -> None:
        self.subsets = tuple(subsets)
        self.baseline = float(baseline)
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith(".left.jpg", ".left.png"):
            parts = rel.split("/")
            if not any(s in parts for s in self.subsets):
                continue
            ext = os.path.splitext(rel)[1]
            stem = rel[: -len(".left" + ext)]
            right, gt = stem + ".right" + ext, stem + ".left.depth.png"
            cam = os.path.join(os.path.dirname(rel), "_camera_settings.json").replace(os.sep, "/")
            if right not in idx or gt not in idx or cam not in idx:
                missing.append(rel)
                continue
            recs.append(Record(stem, rel, right, gt, scene=os.path.dirname(rel), extra={"camera": cam}))
        self._warn_incomplete(missing, "right image, depth or _camera_settings.json")
        return recs

    def _fx(self, rec: Record) -> float:
        cam = rec.extra["camera"]
        if cam not in self._cache:
            data = formats.read_json(self.path(cam))
            try:
                self._cache[cam] = float(data["camera_settings"][0]["intrinsic_settings"]["fx"])
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise DatasetError(f"no camera_settings[0].intrinsic_settings.fx in {self.path(cam)}") from exc
        return self._cache[cam]

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_disparity(self.path(rec.gt), "fallingthings", fx=self._fx(rec), baseline=self.baseline)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": self._fx(rec), "baseline_m": self.baseline}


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
            if "/left/rgb/" not in f"/{rel}" or not _is_image(rel):
                continue
            right = _replace_last(rel, "left/rgb/", "right/rgb/")
            gt = _strip_ext(_replace_last(rel, "left/rgb/", "left/disparity/")) + ".png"
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            scene = rel.split("/dataset/data/")[0] if "/dataset/data/" in rel else os.path.dirname(rel)
            recs.append(Record(_strip_ext(rel), rel, right, gt, scene=scene))
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_disparity(self.path(rec.gt), "fsd")


class CREStereoDataset(StereoDataset):
    """CREStereo synthetic data: ``*_left.disp.png`` uint16, d = v / 32.

    Args:
        subsets: optional subset folders to keep (``tree``, ``shapenet``, ``reflective``, ``hole``).
    """

    name = "crestereo"
    layout = """
<root>/{tree,shapenet,reflective,hole}/**/<id>_left.jpg, <id>_right.jpg, <id>_left.disp.png
"""

    def __init__(self, root: str | os.PathLike, subsets: Sequence[str] | None = None, **kw: Any) -> None:
        self.subsets = tuple(subsets) if subsets else None
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.jpg", "_left.png"):
            if self.subsets and not any(s in rel.split("/") for s in self.subsets):
                continue
            stem = rel[: rel.rfind("_left.")]
            right = stem + "_right" + os.path.splitext(rel)[1]
            gt = stem + "_left.disp.png"
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            recs.append(Record(stem, rel, right, gt, scene=rel.split("/")[0]))
        self._warn_incomplete(missing, "right image or disparity")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_disparity(self.path(rec.gt), "crestereo")


#: Virtual KITTI 2 camera, used when ``intrinsic.txt``/``extrinsic.txt`` are absent (datasets.md §1.5).
VKITTI2_FOCAL_PX = 725.0087
VKITTI2_BASELINE_M = 0.532725


class VKITTI2Dataset(StereoDataset):
    """Virtual KITTI 2: depth PNG in cm, d = fx·B / depth; 65535 (sky) invalid.

    fx and the baseline come from ``intrinsic.txt`` / ``extrinsic.txt`` of the text-GT archive when present
    (baseline = distance of the two camera centres), else from ``focal_px`` / ``baseline_m``.
    """

    name = "vkitti2"
    layout = """
<root>/vkitti_2.0.3_rgb/Scene<XX>/<variation>/frames/rgb/Camera_{0,1}/rgb_<NNNNN>.jpg
<root>/vkitti_2.0.3_depth/Scene<XX>/<variation>/frames/depth/Camera_0/depth_<NNNNN>.png
<root>/vkitti_2.0.3_textgt/Scene<XX>/<variation>/{intrinsic.txt,extrinsic.txt}   (optional)
(archives extracted into one tree without the vkitti_2.0.3_* level are accepted too)
"""

    def __init__(
        self,
        root: str | os.PathLike,
        variations: Sequence[str] | None = None,
        focal_px: float = VKITTI2_FOCAL_PX,
        baseline_m: float = VKITTI2_BASELINE_M,
        **kw: Any,
    ) -> None:
        self.variations = tuple(variations) if variations else None
        self.focal_px, self.baseline_m = float(focal_px), float(baseline_m)
        super().__init__(root, **kw)

    @staticmethod
    def _swap_top(rel: str, kind: str) -> str:
        top, _, rest = rel.partition("/")
        if re.fullmatch(r"vkitti_2[.\d]*_rgb", top):
            return top[: -len("rgb")] + kind + "/" + rest
        return rel

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.files:
            if "/frames/rgb/Camera_0/rgb_" not in rel or not _is_image(rel):
                continue
            head, _, tail = rel.partition("/frames/rgb/Camera_0/rgb_")
            variation = head.rsplit("/", 1)[-1]
            if self.variations and variation not in self.variations:
                continue
            right = f"{head}/frames/rgb/Camera_1/rgb_{tail}"
            gt = self._swap_top(f"{head}/frames/depth/Camera_0/depth_{_strip_ext(tail)}.png", "depth")
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            textgt = self._swap_top(head, "textgt")
            frame = int(re.sub(r"\D", "", _strip_ext(tail)) or 0)
            scene = "/".join(head.split("/")[-2:])
            recs.append(Record(_strip_ext(rel), rel, right, gt, scene=scene, extra={"textgt": textgt, "frame": frame}))
        self._warn_incomplete(missing, "right image or depth")
        return recs

    def _camera(self, rec: Record) -> tuple[float, float]:
        key = rec.extra["textgt"]
        if key not in self._cache:
            self._cache[key] = self._parse_textgt(key)
        table = self._cache[key]
        return table.get(rec.extra["frame"], (self.focal_px, self.baseline_m))

    def _parse_textgt(self, head: str) -> dict[int, tuple[float, float]]:
        intr, extr = self.path(f"{head}/intrinsic.txt"), self.path(f"{head}/extrinsic.txt")
        if not (intr.is_file() and extr.is_file()):
            return {}
        fx: dict[int, float] = {}
        centres: dict[tuple[int, int], np.ndarray] = {}
        try:
            for line in intr.read_text().splitlines()[1:]:
                v = line.split()
                if len(v) >= 3 and int(v[1]) == 0:
                    fx[int(v[0])] = float(v[2])
            for line in extr.read_text().splitlines()[1:]:
                v = line.split()
                if len(v) < 14:
                    continue
                m = np.array([float(t) for t in v[2:14]]).reshape(3, 4)
                centres[(int(v[0]), int(v[1]))] = -m[:, :3].T @ m[:, 3]
        except (ValueError, OSError) as exc:
            raise DatasetError(f"cannot parse Virtual KITTI 2 camera files {intr} / {extr}: {exc}") from exc
        out = {}
        for frame, f in fx.items():
            c0, c1 = centres.get((frame, 0)), centres.get((frame, 1))
            b = float(np.linalg.norm(c0 - c1)) if c0 is not None and c1 is not None else self.baseline_m
            out[frame] = (f, b)
        return out

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        fx, b = self._camera(rec)
        return formats.read_disparity(self.path(rec.gt), "vkitti2", fx=fx, baseline=b)

    def _calib(self, rec: Record) -> dict[str, Any]:
        fx, b = self._camera(rec)
        return {"fx": fx, "baseline_m": b}


#: TartanAir camera (datasets.md §1.6): fx = fy = 320 px at 640×480, baseline 0.25 m.
TARTANAIR_FOCAL_PX = 320.0
TARTANAIR_BASELINE_M = 0.25


class TartanAirDataset(StereoDataset):
    """TartanAir: depth ``.npy`` in metres, d = fx·B / depth (fx = 320 px, B = 0.25 m)."""

    name = "tartanair"
    layout = """
<root>/<ENV>/{Easy,Hard}/P<NNN>/image_left/<NNNNNN>_left.png
<root>/<ENV>/{Easy,Hard}/P<NNN>/image_right/<NNNNNN>_right.png
<root>/<ENV>/{Easy,Hard}/P<NNN>/depth_left/<NNNNNN>_left_depth.npy
"""

    def __init__(
        self,
        root: str | os.PathLike,
        focal_px: float = TARTANAIR_FOCAL_PX,
        baseline_m: float = TARTANAIR_BASELINE_M,
        **kw: Any,
    ) -> None:
        self.focal_px, self.baseline_m = float(focal_px), float(baseline_m)
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.png"):
            if "image_left/" not in rel:
                continue
            right = _replace_last(_replace_last(rel, "image_left/", "image_right/"), "_left.png", "_right.png")
            gt = _replace_last(_replace_last(rel, "image_left/", "depth_left/"), "_left.png", "_left_depth.npy")
            if right not in idx or gt not in idx:
                missing.append(rel)
                continue
            scene = rel.rsplit("/image_left/", 1)[0]
            recs.append(Record(_strip_ext(rel), rel, right, gt, scene=scene))
        self._warn_incomplete(missing, "right image or depth")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        gp = self.path(rec.gt)
        depth = formats.read_npy(gp)
        if depth.ndim != 2:
            raise DatasetError(f"TartanAir depth must be H×W, got shape {depth.shape}: {gp}")
        if np.isnan(depth).any():
            raise DatasetError(f"NaN values in ground truth {gp}")
        return formats.depth_to_disparity(depth, self.focal_px * self.baseline_m)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": self.focal_px, "baseline_m": self.baseline_m}


def _dynamic_replica_fx_baseline(left: dict[str, Any], right: dict[str, Any]) -> tuple[float, float]:
    """(focal px, baseline) of a Dynamic Replica stereo frame from its two pytorch3d viewpoints.

    The focal length is converted from the dataset's NDC convention to pixels; T is converted to OpenCV
    (x and y negated) and the baseline is ``T_left.x − T_right.x``.
    """
    h, w = (float(v) for v in left["image"]["size"])
    vp_l, vp_r = left["viewpoint"], right["viewpoint"]
    fmt = str(vp_l.get("intrinsics_format", "ndc_isotropic")).lower()
    if fmt == "ndc_isotropic":
        rescale = min(w, h) / 2.0
    elif fmt == "ndc_norm_image_bounds":
        rescale = w / 2.0
    else:
        raise ValueError(f"unknown intrinsics format {fmt!r}")
    fx = float(vp_l["focal_length"][0]) * rescale
    baseline = (-float(vp_l["T"][0])) - (-float(vp_r["T"][0]))
    return fx, baseline


class DynamicReplicaDataset(StereoDataset):
    """Dynamic Replica: float16 depth in 16-bit PNG, d = fx·B / depth with cameras from the frame annotations.

    Args:
        split: ``train``, ``valid``, ``test`` or ``real``.
    """

    name = "dynamic-replica"
    layout = """
<root>/<split>/frame_annotations_<split>.jgz      (gzip JSON list of frame annotations)
<root>/<split>/<paths given by image.path, depth.path, mask.path of each annotation>
(<root> may also be the split folder itself)
"""

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        ann_name = f"frame_annotations_{self.split}.jgz"
        split_dir = ""
        if (self.root / self.split / ann_name).is_file():
            split_dir = self.split + "/"
        elif not (self.root / ann_name).is_file():
            return []
        ann_path = self.root / split_dir / ann_name
        try:
            with gzip.open(ann_path, "rt", encoding="utf-8") as f:
                frames = json.load(f)
        except (OSError, ValueError, EOFError) as exc:
            raise DatasetError(f"cannot read Dynamic Replica annotations {ann_path}: {exc}") from exc
        pairs: dict[tuple[str, int], dict[str, dict[str, Any]]] = {}
        for fr in frames:
            try:
                key = (str(fr["sequence_name"]), int(fr["frame_number"]))
                pairs.setdefault(key, {})[str(fr["camera_name"])] = fr
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetError(f"bad frame annotation in {ann_path}: {exc}") from exc
        idx = self.index
        recs, missing = [], []
        for (seq, num), cams in sorted(pairs.items()):
            if "left" not in cams or "right" not in cams:
                missing.append(f"{seq}/{num}")
                continue
            lf, rf = cams["left"], cams["right"]
            left, right = split_dir + lf["image"]["path"], split_dir + rf["image"]["path"]
            depth = split_dir + lf["depth"]["path"] if lf.get("depth") else None
            if left not in idx or right not in idx or (depth is not None and depth not in idx):
                missing.append(left)
                continue
            try:
                fx, baseline = _dynamic_replica_fx_baseline(lf, rf)
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise DatasetError(f"bad camera in {ann_path} for {seq} frame {num}: {exc}") from exc
            extra = {"fx": fx, "baseline": baseline}
            if lf.get("mask"):
                extra["mask"] = split_dir + lf["mask"]["path"]
            recs.append(Record(f"{seq}/{num:06d}", left, right, depth, scene=seq, extra=extra))
        self._warn_incomplete(missing, "a view or its files")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        fxb = rec.extra["fx"] * rec.extra["baseline"]
        return formats.read_disparity(self.path(rec.gt), "dynamic-replica", fx_baseline=fxb)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": rec.extra["fx"], "baseline": rec.extra["baseline"]}


# ----------------------------------------------------------------------------------------------------------
# Stage 3: real data (mostly without ground truth)
# ----------------------------------------------------------------------------------------------------------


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


class InStereo2KDataset(StereoDataset):
    """InStereo2K: ``left_disp.png`` uint16, d = v / 100 (0 invalid). ``split``: ``train``, ``test``, ``all``."""

    name = "instereo2k"
    layout = """
<root>/train/part{1..5}/<NNNNNN>/{left.png,right.png,left_disp.png}
<root>/test/<NNNNNN>/{left.png,right.png,left_disp.png}
"""

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("/left.png"):
            if self.split != "all" and rel.split("/")[0].lower() != self.split:
                continue
            d = rel[: -len("left.png")]
            right, gt = d + "right.png", d + "left_disp.png"
            if right not in idx:
                missing.append(rel)
                continue
            recs.append(
                Record(d.rstrip("/"), rel, right, gt if gt in idx else None, scene=os.path.dirname(d.rstrip("/")))
            )
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_disparity(self.path(rec.gt), "instereo2k")


class Holopix50KDataset(StereoDataset):
    """Holopix50K (no ground truth). ``split``: ``train``, ``val``, ``test`` or ``all``."""

    name = "holopix50k"
    layout = """
<root>/{train,val,test}/left/<id>_left.jpg
<root>/{train,val,test}/right/<id>_right.jpg
"""

    def __init__(self, root: str | os.PathLike, split: str = "train", **kw: Any) -> None:
        self.split = split
        super().__init__(root, **kw)

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for rel in idx.endswith("_left.jpg", "_left.png"):
            if "left/" not in rel:
                continue
            parts = rel.split("/")
            if self.split != "all" and (len(parts) < 3 or parts[-3].lower() != self.split):
                continue
            right = _replace_last(_replace_last(rel, "left/", "right/"), "_left.", "_right.")
            if right not in idx:
                missing.append(rel)
                continue
            recs.append(Record(_strip_ext(rel), rel, right, scene=parts[-3] if len(parts) >= 3 else ""))
        self._warn_incomplete(missing, "right image")
        return recs


def _drivingstereo_seq(stem: str) -> str:
    return stem.split("_", 1)[0]


class DrivingStereoDataset(StereoDataset):
    """DrivingStereo train/test sequences. Sparse GT: half-res d = v / 256, full-res d = v / 128 (0 invalid).

    Args:
        split: ``train`` or ``test``.
        resolution: ``half`` (default, the training release) or ``full``.
        with_gt: read the disparity maps when present (stage 3 can use the pairs without them).
    """

    name = "drivingstereo"
    layout = """
<root>/<split>-left-image/[left-image-<res>-size/]<seq>/<seq>_<timestamp>.{jpg,png}
<root>/<split>-right-image/[right-image-<res>-size/]<seq>/<seq>_<timestamp>.{jpg,png}
<root>/<split>-disparity-map/[disparity-map-<res>-size/]<seq>/<seq>_<timestamp>.png   (optional)
<root>/calib*/.../<seq>.txt   (optional, KITTI-style; 'full' in the path for full resolution)
"""

    def __init__(
        self, root: str | os.PathLike, split: str = "train", resolution: str = "half", with_gt: bool = True, **kw
    ) -> None:
        if resolution not in ("half", "full"):
            raise ValueError(f"resolution must be 'half' or 'full', got {resolution!r}")
        self.split, self.resolution, self.with_gt = split, resolution, with_gt
        super().__init__(root, **kw)

    def _res_ok(self, rel: str) -> bool:
        full = "full-size" in rel or "full_size" in rel
        return full if self.resolution == "full" else not full

    def _by_stem(self, prefix: str, exts: tuple[str, ...]) -> dict[str, str]:
        out = {}
        for rel in self.index.under(prefix):
            if rel.lower().endswith(exts) and self._res_ok(rel):
                out[_stem(rel)] = rel
        return out

    def _find_records(self) -> list[Record]:
        lefts = self._by_stem(f"{self.split}-left-image/", _IMG_EXT)
        rights = self._by_stem(f"{self.split}-right-image/", _IMG_EXT)
        disps = self._by_stem(f"{self.split}-disparity-map/", (".png",)) if self.with_gt else {}
        calibs: dict[str, str] = {}
        for rel in self.index.endswith(".txt"):
            low = rel.lower()
            if "calib" in low and ("full" in low) == (self.resolution == "full"):
                calibs.setdefault(_stem(rel), rel)
        self._calib_files = calibs
        recs, missing = [], []
        for stem, rel in sorted(lefts.items()):
            if stem not in rights:
                missing.append(rel)
                continue
            seq = _drivingstereo_seq(stem)
            recs.append(Record(stem, rel, rights[stem], disps.get(stem), scene=seq, extra={"seq": seq}))
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        enc = "drivingstereo-full" if self.resolution == "full" else "drivingstereo-half"
        return formats.read_disparity(self.path(rec.gt), enc)

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        rel = self._calib_files.get(rec.extra["seq"])
        return formats.read_kitti_calib(self.path(rel)) if rel else None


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
            if "/images/left/" not in f"/{rel}" or not _is_image(rel):
                continue
            right = _replace_last(rel, "images/left/", "images/right/")
            if right not in idx:
                missing.append(rel)
                continue
            seq = rel.rsplit("images/left/", 1)[0].rstrip("/")
            recs.append(Record(_strip_ext(rel), rel, right, scene=seq))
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


class UASOLDataset(StereoDataset):
    """UASOL (used without ground truth). Pairs come from each sequence's ``complete.json``.

    The left frame is ``Data[i]["color_frame_left"]``; the right frame is read from the first key containing
    ``"right"`` in the entry, or from the left name with ``left`` replaced by ``right``. (Only a third-party
    preprocessing script documents this layout; the right-view key is not verified.) The depth frame path (mm)
    is in ``meta["paths"]["depth"]`` when listed.
    """

    name = "uasol"
    layout = """
<root>/<sequence>/complete.json   ({"Data": [{"color_frame_left": <name>, "depth_frame": <name>, ...}, ...]})
<root>/<sequence>/Images/<name>.png
<root>/<sequence>/log.txt         (optional ZED camera parameters)
"""

    def _find_records(self) -> list[Record]:
        idx = self.index
        recs, missing = [], []
        for man in idx.endswith("complete.json"):
            seq = os.path.dirname(man)
            prefix = f"{seq}/" if seq else ""
            data = formats.read_json(self.path(man))
            entries = data.get("Data", []) if isinstance(data, dict) else []
            for e in entries:
                if not isinstance(e, dict) or "color_frame_left" not in e:
                    continue
                lname = str(e["color_frame_left"])
                rkey = next((k for k in e if "right" in k.lower() and isinstance(e[k], str)), None)
                rname = str(e[rkey]) if rkey else lname.replace("left", "right").replace("LEFT", "RIGHT")
                left = self._frame(prefix, lname)
                right = self._frame(prefix, rname)
                if left is None or right is None or left == right:
                    missing.append(f"{prefix}Images/{lname}")
                    continue
                extra = {}
                if e.get("depth_frame"):
                    extra["depth"] = self._frame(prefix, str(e["depth_frame"]))
                recs.append(Record(_strip_ext(left), left, right, scene=seq, extra=extra))
        self._warn_incomplete(missing, "left or right frame")
        return recs

    def _frame(self, prefix: str, name: str) -> str | None:
        for cand in (f"{prefix}Images/{name}", f"{prefix}Images/{name}.png", f"{prefix}Images/{name}.jpg"):
            if cand in self.index:
                return cand
        return None

    def load(self, index: int) -> dict[str, Any]:
        sample = super().load(index)
        depth = self.records[index].extra.get("depth")
        if depth:
            sample["meta"]["paths"]["depth"] = str(self.path(depth))
        return sample


# ----------------------------------------------------------------------------------------------------------
# Evaluation benchmarks
# ----------------------------------------------------------------------------------------------------------


class _KITTIBase(StereoDataset):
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
            recs.append(Record(_strip_ext(name), rel, right, gt if gt in idx else None, noc if noc in idx else None,
                               extra=extra))  # fmt: skip
        self._warn_incomplete(missing, "right image")
        return recs

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return formats.read_disparity(self.path(rec.gt), "kitti")

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        if rec.nonocc is None:
            return None
        _, noc = formats.read_disparity(self.path(rec.nonocc), "kitti")
        return noc & valid if noc.shape == valid.shape else noc

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        c = rec.extra.get("calib")
        return formats.read_kitti_calib(self.path(c)) if c else None


class KITTI2012Dataset(_KITTIBase):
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


class KITTI2015Dataset(_KITTIBase):
    """KITTI 2015 stereo: GT ``disp_occ_0`` (valid), ``disp_noc_0`` (non-occluded), uint16 / 256."""

    name = "kitti2015"
    layout = """
<root>/training/{image_2,image_3}/<NNNNNN>_10.png
<root>/training/{disp_occ_0,disp_noc_0}/<NNNNNN>_10.png
<root>/training/calib_cam_to_cam/<NNNNNN>.txt   (optional, from the separate calibration archive)
"""
    _left, _right, _occ, _noc, _calib_dir = "image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam"


class _PfmCalibDataset(StereoDataset):
    """Shared reading for ETH3D and Middlebury: ``disp0GT.pfm`` (inf = no GT), ``mask0nocc.png`` (255 =
    non-occluded) and a ``calib.txt`` path in ``Record.extra["calib"]``."""

    def _read_gt(self, rec: Record) -> tuple[np.ndarray, np.ndarray]:
        return _read_pfm_gt(self.path(rec.gt), dense=False)

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        if rec.nonocc is None:
            return None
        return (formats.read_mask_png(self.path(rec.nonocc)) == 255) & valid

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        c = rec.extra.get("calib")
        return formats.read_calib(self.path(c)) if c else None


class ETH3DDataset(_PfmCalibDataset):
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


class MiddleburyDataset(_PfmCalibDataset):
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
                if len(parts) < 3 or not _is_image(rel):
                    continue
                folder = parts[-2]
                for kind in ("left-image", "right-image", "disparity-map"):
                    if folder == f"{kind}-{res}-size":
                        found.setdefault(kind, {})[_stem(rel)] = rel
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
        enc = "drivingstereo-full" if self.resolution == "full" else "drivingstereo-half"
        return formats.read_disparity(self.path(rec.gt), enc)


# ----------------------------------------------------------------------------------------------------------
# User data
# ----------------------------------------------------------------------------------------------------------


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
        lefts = {_stem(r): r for r in idx.under("left/") if _is_image(r) and r.count("/") == 1}
        if lefts:
            rights = {_stem(r): r for r in idx.under("right/") if _is_image(r) and r.count("/") == 1}
            gts: dict[str, str] = {}
            for r in idx.under("disparity/"):
                if r.lower().endswith((".pfm", ".npy", ".png")) and r.count("/") == 1:
                    gts.setdefault(_stem(r), r)
            for stem, rel in sorted(lefts.items()):
                if stem not in rights:
                    missing.append(rel)
                    continue
                recs.append(Record(stem, rel, rights[stem], gts.get(stem), scene=""))
        # one folder per pair
        for d, files in sorted(by_dir.items()):
            if d in ("left", "right", "disparity"):
                continue
            names = {os.path.splitext(f)[0]: f for f in sorted(files) if _is_image(f)}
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
            return _read_pfm_gt(gp, dense=False)
        if ext == ".npy":
            return formats.read_disparity(gp, "npy")
        raw = formats.read_png_uint16(gp)
        return raw.astype(np.float32) / np.float32(self.png_scale), raw > 0

    def _read_nonocc(self, rec: Record, valid: np.ndarray) -> np.ndarray | None:
        if rec.nonocc is None:
            return None
        return (formats.read_mask_png(self.path(rec.nonocc)) == 255) & valid

    def _calib(self, rec: Record) -> dict[str, Any] | None:
        c = rec.extra.get("calib")
        return formats.read_calib(self.path(c)) if c else None


# ----------------------------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------------------------

_REGISTRY: dict[str, tuple[type[StereoDataset], dict[str, Any]]] = {
    "sceneflow": (SceneFlowDataset, {}),
    "fallingthings": (FallingThingsDataset, {}),
    "fsd": (FSDDataset, {}),
    "crestereo": (CREStereoDataset, {}),
    "vkitti2": (VKITTI2Dataset, {}),
    "tartanair": (TartanAirDataset, {}),
    "dynamic-replica": (DynamicReplicaDataset, {}),
    "flickr1024": (Flickr1024Dataset, {}),
    "instereo2k": (InStereo2KDataset, {}),
    "holopix50k": (Holopix50KDataset, {}),
    "drivingstereo": (DrivingStereoDataset, {}),
    "southkensv": (SouthKenSVDataset, {}),
    "uasol": (UASOLDataset, {}),
    "kitti2012": (KITTI2012Dataset, {}),
    "kitti2015": (KITTI2015Dataset, {}),
    "eth3d": (ETH3DDataset, {}),
    "middlebury": (MiddleburyDataset, {}),
    "middlebury-f": (MiddleburyDataset, {"resolution": "F"}),
    "middlebury-h": (MiddleburyDataset, {"resolution": "H"}),
    "middlebury-q": (MiddleburyDataset, {"resolution": "Q"}),
    "drivingstereo-weather": (DrivingStereoWeatherDataset, {}),
    "folder": (FolderDataset, {}),
}


def list_datasets() -> list[str]:
    """Names accepted by :func:`build_dataset`, in registry order."""
    return list(_REGISTRY)


def dataset_layout(name: str) -> str:
    """The expected on-disk layout of dataset ``name`` (text)."""
    return _lookup(name)[0].layout.strip("\n")


def _lookup(name: str) -> tuple[type[StereoDataset], dict[str, Any]]:
    key = name.lower().replace("_", "-")
    if key not in _REGISTRY:
        raise DatasetError(f"unknown dataset {name!r}; known: {', '.join(_REGISTRY)}")
    return _REGISTRY[key]


def build_dataset(name: str, root: str | os.PathLike, **kwargs: Any) -> StereoDataset:
    """Create dataset ``name`` (see :func:`list_datasets`) over ``root``; ``kwargs`` go to its class."""
    cls, defaults = _lookup(name)
    return cls(root, **{**defaults, **kwargs})
