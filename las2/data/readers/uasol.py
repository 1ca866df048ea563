"""UASOL: pairs from each sequence's ``complete.json``; uint16 PNG depth in mm (not used as ground truth)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.readers.base import Record, Sample, StereoDataset, strip_ext, write_fake_image
from las2.data.readers.records import DatasetRecord, register_dataset


def _read_uasol(path: formats.PathLike, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "uasol")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "uasol")
    raw = formats.read_png_uint16(path)
    return formats.depth_to_disparity(raw.astype(np.float32) / np.float32(1000.0), fx * baseline)


def _write_uasol(path, disp, valid, fx: float | None = None, baseline: float | None = None, **_):
    fx = formats.need_param({"fx": fx}, "fx", "uasol")
    baseline = formats.need_param({"baseline": baseline}, "baseline", "uasol")
    depth = formats.disparity_to_depth(disp, fx * baseline, formats.valid_or_positive(np.asarray(disp), valid))
    v = np.round(np.where(np.isfinite(depth), depth, 0) * 1000.0)
    ok = np.isfinite(depth) & (v <= 65535)
    raw = np.zeros(depth.shape, dtype=np.uint16)
    raw[ok] = np.maximum(v[ok], 1).astype(np.uint16)
    formats.write_png_uint16(path, raw)


#: The ``uasol`` encoding (reader, writer) of :data:`las2.data.readers.DISPARITY_ENCODINGS`.
UASOL = formats.Encoding(_read_uasol, _write_uasol)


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
                recs.append(Record(strip_ext(left), left, right, scene=seq, extra=extra))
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


def write_fake(root: Path, samples: list[Sample]) -> None:
    """Write ``samples`` (renders with exact ground truth) under ``root`` in this dataset's official layout."""
    seq = root / "seq_0"
    data = []
    for i, s in enumerate(samples):
        write_fake_image(seq / "Images" / f"left_{i:04d}.png", s["left"])
        write_fake_image(seq / "Images" / f"right_{i:04d}.png", s["right"])
        depth_mm = formats.disparity_to_depth(s["disparity"], 100.0 * 120.0)  # fx 100 px, B 120 mm
        raw = np.where(np.isfinite(depth_mm), np.clip(np.rint(depth_mm), 0, 65535), 0).astype(np.uint16)
        formats.write_png_uint16(seq / "Images" / f"depth_{i:04d}.png", raw)
        data.append({"color_frame_left": f"left_{i:04d}", "color_frame_right": f"right_{i:04d}",
                     "depth_frame": f"depth_{i:04d}", "m": np.eye(4).tolist()})  # fmt: skip
    (seq / "complete.json").write_text(json.dumps({"Data": data}))


register_dataset(DatasetRecord("uasol", UASOLDataset, write_fake=write_fake, encodings={"uasol": UASOL}))
