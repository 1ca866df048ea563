"""Stereo data: file formats, dataset readers, augmentation, procedural scenes, batching.

Sample dict (the contract shared by training and evaluation)::

    left, right   uint8 numpy H×W×3 RGB
    disparity     float32 numpy H×W, left-view disparity in px, 0 where invalid; None without ground truth
    valid         bool H×W or None
    nonocc        bool H×W or None
    meta          dict: dataset, name, scene, index, paths, calib (when the dataset has one), ...

Modules: :mod:`~las2.data.formats` (image, PFM, 16-bit PNG, calibration files; generic disparity encodings),
:mod:`~las2.data.readers` (``build_dataset``, ``list_datasets``; one module a dataset, each with its encoding
and its fake-layout writer ``write_fake_dataset``), :mod:`~las2.data.index` (cached file listing),
:mod:`~las2.data.augmentation` (crop, rescale, flip, photometric), :mod:`~las2.data.synthetic` (``render_pair``),
:mod:`~las2.data.collate` (``collate_stereo``), :mod:`~las2.data.speed` (data-loading speed measurements).
Mixing datasets and seeding augmentation per sample is the trainer's job (:mod:`las2.train.batches`).
Names below are imported lazily.
"""

from __future__ import annotations

from las2._package import lazy_getattr

_LAZY = {
    "build_dataset": "las2.data.readers",
    "list_datasets": "las2.data.readers",
    "dataset_layout": "las2.data.readers",
    "StereoDataset": "las2.data.readers",
    "FileIndex": "las2.data.index",
    "PhotometricConfig": "las2.data.augmentation",
    "random_crop": "las2.data.augmentation",
    "photometric": "las2.data.augmentation",
    "render_pair": "las2.data.synthetic",
    "SyntheticStereoDataset": "las2.data.synthetic",
    "collate_stereo": "las2.data.collate",
    "write_fake_dataset": "las2.data.readers",
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
