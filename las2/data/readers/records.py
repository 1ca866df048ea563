"""One record per dataset name: its reader, default arguments, fake writer, fake camera and disparity encodings.

Every reader module ends with its :func:`register_dataset` calls; :mod:`las2.data.readers` imports the modules
and serves :func:`~las2.data.readers.build_dataset`, the fakes and the encodings from these records only. Sets
that are not a reader of files (the procedural scenes, pseudo-labelled pairs, the real-mix benchmark) register
the same way from their own modules, with a ``factory`` that takes ``(root, **options)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from las2.data import formats
from las2.errors import DatasetError

Sample = dict[str, Any]


@dataclass(frozen=True)
class DatasetRecord:
    """What las2 knows about one dataset name.

    Attributes:
        name: the name :func:`las2.data.build_dataset` takes (lower case, ``-`` between words).
        factory: the reader class (or a function) called as ``factory(root, **defaults, **options)``; or
            ``"module:attribute"``, imported on first use (sets built in higher layers: training, evaluation).
        defaults: default keyword arguments of ``factory`` for this name (e.g. a Middlebury resolution).
        write_fake: ``write_fake(root, samples)`` writes rendered pairs in the dataset's layout (tests), or None.
        fake_camera: focal length (px) and baseline (m, or the stored depth's unit) of a depth-encoded fake.
        encodings: the disparity encodings this dataset introduces, by encoding name.
        layout: the expected on-disk layout (text); by default the reader class's ``layout``.
        kind: ``"reader"`` (files in an official layout; what :func:`~las2.data.readers.list_datasets` lists),
            ``"generated"`` (no files: procedural scenes) or ``"derived"`` (built from other sets: pseudo-labelled
            pairs, the real-mix benchmark).
    """

    name: str
    factory: Callable[..., Any] | str
    defaults: dict[str, Any] = field(default_factory=dict)
    write_fake: Callable[[Path, list[Sample]], None] | None = None
    fake_camera: dict[str, float] | None = None
    encodings: dict[str, formats.Encoding] = field(default_factory=dict)
    layout: str | None = None
    kind: str = "reader"

    def resolve(self) -> Callable[..., Any]:
        """The factory itself (imported first when it is given as ``"module:attribute"``)."""
        if isinstance(self.factory, str):
            import importlib

            module, _, attribute = self.factory.partition(":")
            return getattr(importlib.import_module(module), attribute)
        return self.factory

    def describe_layout(self) -> str:
        text = self.layout if self.layout is not None else getattr(self.resolve(), "layout", "")
        return str(text).strip("\n")


DATASET_RECORDS: dict[str, DatasetRecord] = {}
"""Dataset name → its record, in registration order."""
ENCODINGS: dict[str, formats.Encoding] = {"pfm": formats.PFM_DISPARITY, "npy": formats.NPY_DISPARITY}
"""Disparity encoding name → :class:`las2.data.formats.Encoding`: the generic ones, then the datasets' own."""


def register_dataset(record: DatasetRecord) -> DatasetRecord:
    """Add ``record`` (a name registered twice must be the same record) and the encodings it introduces."""
    known = DATASET_RECORDS.get(record.name)
    if known is not None and known != record:
        raise ValueError(f"dataset {record.name!r} is registered twice")
    DATASET_RECORDS[record.name] = record
    for name, encoding in record.encodings.items():
        if ENCODINGS.get(name, encoding) is not encoding:
            raise ValueError(f"disparity encoding {name!r} is registered twice")
        ENCODINGS[name] = encoding
    return record


def dataset_record(name: str) -> DatasetRecord:
    """The record of ``name`` (case and ``_``/``-`` do not matter); an unknown name is a :class:`DatasetError`."""
    key = str(name).lower().replace("_", "-")
    if key not in DATASET_RECORDS:
        raise DatasetError(f"unknown dataset {name!r}; known: {', '.join(DATASET_RECORDS)}")
    return DATASET_RECORDS[key]
