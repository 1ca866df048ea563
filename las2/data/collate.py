"""Batching of sample dicts into tensors (``collate_fn`` for ``torch.utils.data.DataLoader``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from las2.errors import InputError

__all__ = ["collate_stereo"]


def collate_stereo(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of samples into a batch.

    Args:
        samples: sample dicts of equal image size (crop first, e.g. with
            :func:`las2.data.augmentation.random_crop`).

    Returns:
        dict with ``left``, ``right``: float32 B×3×H×W in 0..255; ``disparity``: float32 B×1×H×W in px, or None
        when no sample has ground truth; ``valid``: bool B×1×H×W (False for samples without ground truth), or
        None; ``nonocc``: bool B×1×H×W when every sample has one, else None; ``meta``: list of the samples'
        meta dicts.

    Raises:
        InputError: when the samples differ in size.
    """
    import torch

    if not samples:
        raise InputError("collate_stereo needs at least one sample")
    shapes = {tuple(s["left"].shape[:2]) for s in samples} | {tuple(s["right"].shape[:2]) for s in samples}
    if len(shapes) != 1:
        names = [(s.get("meta") or {}).get("name", "?") for s in samples]
        raise InputError(
            f"cannot batch samples of different sizes {sorted(shapes)} ({names}); crop them to one size first"
        )
    h, w = next(iter(shapes))

    def images(key: str) -> torch.Tensor:
        arr = np.stack([np.asarray(s[key], dtype=np.uint8) for s in samples])
        return torch.from_numpy(arr).permute(0, 3, 1, 2).float().contiguous()

    batch: dict[str, Any] = {"left": images("left"), "right": images("right")}
    have = [s.get("disparity") is not None for s in samples]
    if any(have):
        disp = np.zeros((len(samples), 1, h, w), dtype=np.float32)
        valid = np.zeros((len(samples), 1, h, w), dtype=bool)
        for i, s in enumerate(samples):
            if not have[i]:
                continue
            d = np.asarray(s["disparity"], dtype=np.float32)
            v = s.get("valid")
            v = np.isfinite(d) if v is None else np.asarray(v, dtype=bool)
            if d.shape != (h, w) or v.shape != (h, w):
                raise InputError(f"ground truth of sample {i} is {d.shape}, images are {(h, w)}")
            disp[i, 0] = np.where(v, d, 0)
            valid[i, 0] = v
        batch["disparity"] = torch.from_numpy(disp)
        batch["valid"] = torch.from_numpy(valid)
    else:
        batch["disparity"] = None
        batch["valid"] = None
    if all(s.get("nonocc") is not None for s in samples):
        batch["nonocc"] = torch.from_numpy(np.stack([np.asarray(s["nonocc"], bool) for s in samples])[:, None])
    else:
        batch["nonocc"] = None
    batch["meta"] = [s.get("meta") or {} for s in samples]
    return batch
