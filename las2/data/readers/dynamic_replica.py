"""Dynamic Replica: uint16 PNG holding float16 depth bits, d = fx·B / depth, cameras from the frame annotations."""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset
from las2.errors import DatasetError


def _read_dynamic_replica(path: formats.PathLike, fx_baseline: float | None = None, **_):
    fxb = formats.need_param({"fx_baseline": fx_baseline}, "fx_baseline", "dynamic-replica")
    raw = formats.read_png_uint16(path)
    depth = raw.view(np.float16).astype(np.float32)
    return formats.depth_to_disparity(depth, fxb, min_depth=1e-5)


def _write_dynamic_replica(path, disp, valid, fx_baseline: float | None = None, **_):
    fxb = formats.need_param({"fx_baseline": fx_baseline}, "fx_baseline", "dynamic-replica")
    depth = formats.disparity_to_depth(disp, fxb, formats.valid_or_positive(np.asarray(disp), valid))
    depth[~np.isfinite(depth)] = 0.0
    formats.write_png_uint16(path, depth.astype(np.float16).view(np.uint16))


#: The ``dynamic-replica`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
DYNAMIC_REPLICA = formats.Encoding(_read_dynamic_replica, _write_dynamic_replica)


#: Camera of the fake layout: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERA: dict[str, float] = {"fx": 60.0, "baseline": 0.1}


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
        return formats.read_encoded(self.path(rec.gt), DYNAMIC_REPLICA, fx_baseline=fxb)

    def _calib(self, rec: Record) -> dict[str, Any]:
        return {"fx": rec.extra["fx"], "baseline": rec.extra["baseline"]}


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    cam = FAKE_CAMERA
    split = root / "train"
    h, w = samples[0]["left"].shape[:2]
    f_ndc = cam["fx"] / (min(w, h) / 2.0)  # ndc_isotropic
    frames = []
    for i, s in enumerate(samples):
        for view, img, tx in (("left", s["left"], 0.0), ("right", s["right"], cam["baseline"])):
            rel_img = f"seq_a/images/{view}_{i:06d}.png"
            rel_depth = f"seq_a/depths/{view}_{i:06d}.geometric.png"
            write_fake_image(split / rel_img, img)
            if view == "left":
                formats.write_encoded(split / rel_depth, s["disparity"], DYNAMIC_REPLICA,
                                        fx_baseline=cam["fx"] * cam["baseline"])  # fmt: skip
            frames.append({
                "sequence_name": "seq_a", "frame_number": i, "frame_timestamp": float(i), "camera_name": view,
                "image": {"path": rel_img, "size": [h, w]},
                "depth": {"path": rel_depth, "scale_adjustment": 1.0, "mask_path": None} if view == "left" else None,
                "mask": None,
                "viewpoint": {"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "T": [tx, 0.0, 0.0],
                              "focal_length": [f_ndc, f_ndc], "principal_point": [0.0, 0.0],
                              "intrinsics_format": "ndc_isotropic"},
            })  # fmt: skip
    split.mkdir(parents=True, exist_ok=True)
    with gzip.open(split / "frame_annotations_train.jgz", "wt", encoding="utf-8") as f:
        json.dump(frames, f)


register_dataset(
    DatasetRecord(
        "dynamic-replica",
        DynamicReplicaDataset,
        write_fake=write_fake,
        fake_camera=FAKE_CAMERA,
        encodings={"dynamic-replica": DYNAMIC_REPLICA},
    )
)
