"""Open a benchmark's training split (with ground truth) under the name ``las2 eval --dataset`` uses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import DatasetError, InputError
from las2.eval.protocol import PROTOCOLS

# real-mix: (dataset name, sub-folder of the root) of the benchmarks it gathers
REAL_MIX_PARTS = (("middlebury-q", "MiddEval3"), ("eth3d", "ETH3D"), ("kitti2015", "KITTI2015"))


def load_benchmark(name: str, root: str | Path, **kwargs: Any) -> Any:
    """The dataset (sized, indexable, yielding sample dicts) of benchmark ``name`` under ``root``.

    Benchmark names are those of :data:`las2.eval.protocol.PROTOCOLS`, each a dataset record of
    :func:`las2.data.readers.build_dataset` (training split, ground truth included). A root that does
    not hold the benchmark raises :class:`las2.errors.DatasetError` showing the expected layout; pairs
    with a missing file are left out by the dataset (it logs how many), pairs without ground truth are
    kept and counted by the evaluation. ``real-mix`` is :class:`RealMixBenchmark`.
    """
    if name not in PROTOCOLS:
        raise InputError(f"unknown benchmark {name!r}; choose one of: {', '.join(PROTOCOLS)}")
    from las2.data.readers import build_dataset

    return build_dataset(name, Path(root), **kwargs)


def skimage_motorcycle_sample() -> dict[str, Any]:
    """scikit-image's Middlebury 2014 Motorcycle pair (741×500) as a sample dict: dense left disparity (px),
    ``valid`` = finite ground truth, no non-occlusion mask."""
    try:
        from skimage.data import stereo_motorcycle
    except ImportError as exc:  # pragma: no cover - scikit-image is a core dependency
        raise DatasetError("the scikit-image Motorcycle pair needs scikit-image (pip install scikit-image)") from exc
    left, right, disparity = stereo_motorcycle()
    disparity = np.asarray(disparity, dtype=np.float32)
    return {
        "left": np.ascontiguousarray(left),
        "right": np.ascontiguousarray(right),
        "disparity": disparity,
        "valid": np.isfinite(disparity) & (disparity > 0),
        "nonocc": None,
        "meta": {"name": "skimage/Motorcycle", "dataset": "skimage"},
    }


class RealMixBenchmark:
    """Every training pair with ground truth of the MiddEval3 quarter-resolution (``ROOT/MiddEval3``), ETH3D
    two-view (``ROOT/ETH3D``) and KITTI 2015 (``ROOT/KITTI2015``) layouts found under ``root``, then
    scikit-image's Motorcycle pair (``include_skimage``). Sub-folders that are absent are left out (listed in
    ``missing``); a root holding none of them and ``include_skimage=False`` is an error.

    Sample names are prefixed with their benchmark (``middlebury-q/Motorcycle``).
    """

    name = "real-mix"

    def __init__(self, root: str | Path, include_skimage: bool = True) -> None:
        from las2.data.readers import build_dataset

        self.root = Path(root)
        self.parts: list[tuple[str, Any]] = []
        self.missing: list[str] = []
        for dataset_name, folder in REAL_MIX_PARTS:
            path = self.root / folder
            if not path.is_dir():
                self.missing.append(str(path))
                continue
            self.parts.append((dataset_name, build_dataset(dataset_name, path)))
        self.include_skimage = bool(include_skimage)
        if not self.parts and not self.include_skimage:
            raise DatasetError(
                f"{self.root} holds none of {', '.join(f for _, f in REAL_MIX_PARTS)} (expected "
                "ROOT/MiddEval3/trainingQ/<scene>, ROOT/ETH3D/two_view_training[_gt]/<scene>, "
                "ROOT/KITTI2015/training/{image_2,image_3,disp_occ_0})"
            )
        self._index = [(k, i) for k, (_, d) in enumerate(self.parts) for i in range(len(d))]
        if self.include_skimage:
            self._index.append((-1, 0))

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> dict[str, Any]:
        part, item = self._index[index]
        if part < 0:
            return skimage_motorcycle_sample()
        dataset_name, dataset = self.parts[part]
        sample = dataset[item]
        meta = dict(sample.get("meta") or {})
        meta["name"] = f"{dataset_name}/{meta.get('name') or meta.get('scene') or item}"
        return {**sample, "meta": meta}

    def __repr__(self) -> str:
        sizes = ", ".join(f"{n}: {len(d)}" for n, d in self.parts)
        return f"RealMixBenchmark({self.root}, {sizes}, skimage: {int(self.include_skimage)})"


def scored_ground_truth(sample: dict[str, Any], max_disp: float = 192.0) -> tuple[np.ndarray, np.ndarray]:
    """A sample's ground truth as it is scored: (disparity float32 H×W px, 0 outside the mask; mask bool H×W of
    the finite, positive disparities under ``max_disp`` that the sample's own ``valid`` keeps)."""
    gt = np.asarray(sample["disparity"], dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(gt) & (gt > 0) & (gt < max_disp)
    if sample.get("valid") is not None:
        valid &= np.asarray(sample["valid"], bool)
    return np.where(valid, gt, 0.0).astype(np.float32), valid
