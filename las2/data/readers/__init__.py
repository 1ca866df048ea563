"""Stereo dataset readers in their official on-disk layouts, one dataset a module, plus a folder-of-pairs reader.

Every reader is a map-style dataset (``len(ds)``, ``ds[i]``; usable with ``torch.utils.data.DataLoader``)
whose items are sample dicts::

    left, right   uint8 H×W×3 RGB (grayscale tiled, alpha dropped)
    disparity     float32 H×W, left-view disparity in px, 0 where invalid; None without ground truth
    valid         bool H×W (ground truth present), or None
    nonocc        bool H×W (non-occluded pixels) where the dataset provides it, else None
    meta          dict: dataset, name (stable, unique within the dataset), scene, index, paths, calib (if any)

Create readers by name with :func:`build_dataset` (``list_datasets()`` lists the names); layouts, encodings
and masks follow ``shared/docs/datasets.md``. File listing goes through :class:`las2.data.index.FileIndex`
(cached), so building a dataset over a million files takes seconds, not minutes.

Each module holds one dataset: its reader class, its disparity encoding (a :class:`las2.data.formats.Encoding`)
and ``write_fake(root, samples)``, which writes rendered pairs in its layout (:func:`write_fake_dataset`), so
the reader can be tested end to end without the real download. :mod:`las2.data.readers.base` holds what they
share, and :mod:`las2.data.readers.records` the registry: a new dataset is one module here that ends with its
:func:`register_dataset` call (reader, defaults, fake writer, fake camera, encodings), plus its name in the
import list below.

Bad input: a missing root or a root without samples raises :class:`DatasetError` showing the expected layout;
an unreadable, truncated or size-mismatched file, or NaN/inf where the format has no invalid marker, raises
:class:`DatasetError` naming the file; with ``on_error="skip"`` such samples are replaced by the next good one
and counted in ``ds.failures`` (per process: each loader worker counts its own).

Disparity encodings by name (:data:`DISPARITY_ENCODINGS`, :func:`read_disparity`, :func:`write_disparity`):

===================== =====================================================================================
``pfm``               float32 PFM, non-finite = invalid (SceneFlow, ETH3D, Middlebury)
``npy``               float32 ``.npy`` disparity in px, non-finite or <= 0 = invalid (user data)
``kitti``             uint16 PNG, d = v / 256, v = 0 invalid (KITTI 2012/2015, DrivingStereo half-res)
``drivingstereo-full`` uint16 PNG, d = v / 128, v = 0 invalid (DrivingStereo full-res / weather)
``instereo2k``        uint16 PNG, d = v / 100, v = 0 invalid
``crestereo``         uint16 PNG, d = v / 32, v = 0 invalid
``fsd``               RGB8 PNG, d = (R·255² + G·255 + B) / 1000 (FoundationStereo FSD), 0 = invalid
``fallingthings``     uint16 PNG depth in 0.1 mm, d = fx·B / (v·1e-4 m); needs ``fx``; ``baseline`` 0.06 m
``vkitti2``           uint16 PNG depth in cm, d = fx·B / (v / 100); v = 0 or 65535 (sky) invalid
``tartanair``         float ``.npy`` depth in metres, d = fx·B / depth
``dynamic-replica``   uint16 PNG holding float16 depth bits, d = fx·B / depth; depth < 1e-5 invalid;
                      needs ``fx_baseline`` (focal px × baseline, same unit as depth)
``uasol``             uint16 PNG depth in mm, d = fx·B / (v / 1000), v = 0 invalid; needs ``fx``, ``baseline`` (m)
===================== =====================================================================================
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers import (  # noqa: F401  (each module registers its datasets)
    crestereo,
    drivingstereo,
    drivingstereo_weather,
    dynamic_replica,
    eth3d,
    fallingthings,
    flickr1024,
    folder,
    fsd,
    holopix50k,
    instereo2k,
    kitti,
    middlebury,
    sceneflow,
    southkensv,
    tartanair,
    uasol,
    vkitti2,
)
from las2.data.readers.base import Failure, Record, StereoDataset
from las2.data.readers.crestereo import CREStereoDataset
from las2.data.readers.drivingstereo import DrivingStereoDataset
from las2.data.readers.drivingstereo_weather import DrivingStereoWeatherDataset
from las2.data.readers.dynamic_replica import DynamicReplicaDataset
from las2.data.readers.eth3d import ETH3DDataset
from las2.data.readers.fallingthings import FallingThingsDataset
from las2.data.readers.flickr1024 import Flickr1024Dataset
from las2.data.readers.folder import FolderDataset
from las2.data.readers.fsd import FSDDataset
from las2.data.readers.holopix50k import Holopix50KDataset
from las2.data.readers.instereo2k import InStereo2KDataset
from las2.data.readers.kitti import KITTI2012Dataset, KITTI2015Dataset
from las2.data.readers.middlebury import MiddleburyDataset
from las2.data.readers.records import (
    DATASET_RECORDS,
    ENCODINGS,
    DatasetRecord,
    dataset_record,
    register_dataset,
)
from las2.data.readers.sceneflow import SceneFlowDataset
from las2.data.readers.southkensv import SouthKenSVDataset
from las2.data.readers.tartanair import TartanAirDataset
from las2.data.readers.uasol import UASOLDataset
from las2.data.readers.vkitti2 import VKITTI2Dataset
from las2.errors import InputError

__all__ = [
    "Record",
    "Failure",
    "StereoDataset",
    "DatasetRecord",
    "DATASET_RECORDS",
    "register_dataset",
    "dataset_record",
    "DATASETS",
    "build_dataset",
    "list_datasets",
    "dataset_layout",
    "DISPARITY_ENCODINGS",
    "read_disparity",
    "write_disparity",
    "FAKE_CAMERAS",
    "FAKE_WRITERS",
    "fake_dataset_names",
    "write_fake_dataset",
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

Sample = dict[str, Any]


class _RecordView(Mapping[str, Any]):
    """A read-only view of the dataset records, ``name → pick(record)``, over the names where it is not None."""

    def __init__(self, pick: Callable[[DatasetRecord], Any]) -> None:
        self._pick = pick

    def _items(self) -> dict[str, Any]:
        return {n: v for n, r in DATASET_RECORDS.items() if (v := self._pick(r)) is not None}

    def __getitem__(self, name: str) -> Any:
        return self._items()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())


register_dataset(
    DatasetRecord(
        "synthetic",
        "las2.data.synthetic:synthetic_dataset",
        layout="procedural rectified scenes rendered on the fly (no files; options num_samples, height, width, seed)",
        kind="generated",
    )
)
register_dataset(
    DatasetRecord(
        "pseudo",
        "las2.train.dataset_specs:pseudo_dataset",
        layout="ROOT: image pairs (the 'folder' dataset, or 'pairs: NAME'); 'labels': las2 pseudo-label output",
        kind="derived",
    )
)
register_dataset(
    DatasetRecord(
        "real-mix",
        "las2.eval.benchmark_sets:RealMixBenchmark",
        layout="ROOT/MiddEval3/trainingQ/<scene>, ROOT/ETH3D/two_view_training[_gt]/<scene>, "
        "ROOT/KITTI2015/training/{image_2,image_3,disp_occ_0} (any of them), plus scikit-image's Motorcycle",
        kind="derived",
    )
)

#: Dataset name → (reader, default keyword arguments) of the readers, from the records, in registration order.
DATASETS: Mapping[str, tuple[Any, dict[str, Any]]] = _RecordView(
    lambda r: (r.factory, r.defaults) if r.kind == "reader" else None
)
#: Dataset name → ``write_fake(root, samples)``, from the records.
FAKE_WRITERS: Mapping[str, Callable[[Path, list[Sample]], None]] = _RecordView(lambda r: r.write_fake)
#: Cameras of the depth-encoded fakes: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERAS: Mapping[str, dict[str, float]] = _RecordView(lambda r: r.fake_camera)
#: Encoding name → :class:`las2.data.formats.Encoding` (reader ``(path, **params) -> (disp, valid)``, writer
#: ``(path, disp, valid, **params) -> None``): the generic ones and those the records introduce.
DISPARITY_ENCODINGS: dict[str, formats.Encoding] = ENCODINGS


def list_datasets(kind: str | None = "reader") -> list[str]:
    """Dataset names in registration order: the readers of files (default), or every name :func:`build_dataset`
    accepts (``kind=None``), or those of one kind (``"generated"``, ``"derived"``)."""
    return [n for n, r in DATASET_RECORDS.items() if kind is None or r.kind == kind]


def dataset_layout(name: str) -> str:
    """The expected on-disk layout of dataset ``name`` (text)."""
    return dataset_record(name).describe_layout()


def build_dataset(name: str, root: str | os.PathLike | None, **kwargs: Any) -> Any:
    """Create dataset ``name`` (any of ``list_datasets(kind=None)``) over ``root``; ``kwargs`` go to its factory.

    A reader of files needs a ``root``; the procedural scenes take none."""
    record = dataset_record(name)
    if root is None and record.kind == "reader":
        raise InputError(f"dataset {name!r} needs a 'root' folder:\n{record.describe_layout()}")
    return record.resolve()(root, **{**record.defaults, **kwargs})


def _encoding(name: str) -> formats.Encoding:
    try:
        return DISPARITY_ENCODINGS[name]
    except KeyError:
        raise ValueError(f"unknown disparity encoding {name!r}; known: {sorted(DISPARITY_ENCODINGS)}") from None


def read_disparity(path: str | os.PathLike, encoding: str, **params: Any) -> tuple[np.ndarray, np.ndarray]:
    """Read ground truth in one of :data:`DISPARITY_ENCODINGS` and decode it to disparity in pixels.

    Args:
        path: the GT file.
        encoding: encoding name (see the module docstring).
        **params: camera values for depth encodings: ``fx`` (px) and ``baseline`` (m) for ``fallingthings``,
            ``vkitti2``, ``tartanair``, ``uasol``; ``fx_baseline`` for ``dynamic-replica``.

    Returns:
        ``(disparity float32 H×W px, 0 where invalid; valid bool H×W)``.
    """
    return formats.read_encoded(path, _encoding(encoding), **params)


def write_disparity(
    path: str | os.PathLike, disparity: np.ndarray, encoding: str, valid: np.ndarray | None = None, **params: Any
) -> None:
    """Encode a float disparity map (px) in one of :data:`DISPARITY_ENCODINGS` and write it.

    Pixels where ``valid`` is False (or the disparity is not finite or <= 0 for the integer encodings) are
    written as the encoding's invalid marker. Depth encodings take the same camera ``params`` as the reader.
    """
    formats.write_encoded(path, disparity, _encoding(encoding), valid, **params)


def fake_dataset_names() -> list[str]:
    """Dataset names :func:`write_fake_dataset` can write (all of ``list_datasets()``)."""
    return list(FAKE_WRITERS)


def write_fake_dataset(
    name: str,
    root: str | os.PathLike,
    num_samples: int = 2,
    height: int = 48,
    width: int = 96,
    seed: int = 0,
    **render_kwargs: Any,
) -> list[Sample]:
    """Render ``num_samples`` pairs with :func:`las2.data.synthetic.render_pair` and write them under ``root`` in
    the layout and encoding of dataset ``name``, with this project's own writers.

    The records of the written dataset come out in the order of the returned samples
    (``build_dataset(name, root)[i]`` ↔ ``samples[i]``). Where an encoding cannot represent a value (e.g.
    FallingThings depth beyond 6.55 m), the pixel is written with the encoding's invalid marker, as the real
    datasets do.

    Returns:
        the rendered samples (with exact ground truth, before any encoding), in record order.
    """
    from las2.data.synthetic import render_pair, sample_seed

    writer = DATASET_RECORDS[name].write_fake if name in DATASET_RECORDS else None
    if writer is None:
        raise ValueError(f"no fake writer for {name!r}; known: {', '.join(FAKE_WRITERS)}")
    samples = [
        render_pair(sample_seed(seed, i), height, width, return_right_disparity=True, **render_kwargs)
        for i in range(num_samples)
    ]
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    writer(root, samples)
    return samples
