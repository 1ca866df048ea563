"""Stereo data: file formats, dataset readers, mixtures, augmentation, procedural scenes, batching.

Sample dict (the contract shared by training and evaluation)::

    left, right   uint8 numpy H×W×3 RGB
    disparity     float32 numpy H×W, left-view disparity in px, 0 where invalid; None without ground truth
    valid         bool H×W or None
    nonocc        bool H×W or None
    meta          dict: dataset, name, scene, index, paths, calib (when the dataset has one), ...

Modules: :mod:`~las2.data.formats` (PFM, KITTI PNG, calib, per-dataset encodings), :mod:`~las2.data.datasets`
(``build_dataset``, ``list_datasets``), :mod:`~las2.data.index` (cached file listing),
:mod:`~las2.data.mixture`, :mod:`~las2.data.augmentation`, :mod:`~las2.data.synthetic` (``render_pair``),
:mod:`~las2.data.collate` (``collate_stereo``), :mod:`~las2.data.fabricate` (fake datasets in official layouts),
:mod:`~las2.data.benchmark` (speed measurements). Names below are imported lazily.
"""

from __future__ import annotations

from las2._lazy import lazy_getattr

_LAZY = {
    "build_dataset": "las2.data.datasets",
    "list_datasets": "las2.data.datasets",
    "dataset_layout": "las2.data.datasets",
    "StereoDataset": "las2.data.datasets",
    "FileIndex": "las2.data.index",
    "StereoMixture": "las2.data.mixture",
    "build_stage1_mixture": "las2.data.mixture",
    "STAGE1_DATASETS": "las2.data.mixture",
    "StereoAugmentation": "las2.data.augmentation",
    "PhotometricConfig": "las2.data.augmentation",
    "random_crop": "las2.data.augmentation",
    "photometric": "las2.data.augmentation",
    "render_pair": "las2.data.synthetic",
    "SyntheticStereoDataset": "las2.data.synthetic",
    "collate_stereo": "las2.data.collate",
    "write_fake_dataset": "las2.data.fabricate",
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
