"""Write small fake datasets in the official on-disk layouts, from procedural renders with exact ground truth.

:func:`write_fake_dataset` renders pairs with :func:`las2.data.synthetic.render_pair` and writes them with
this project's own writers (:mod:`las2.data.formats`) in the layout and encoding of a named dataset, so that
the dataset readers can be checked end to end (layout discovery, decoding, masks, calibration) without the real
downloads, and so that loaders can be benchmarked on real files. The records of the written dataset come out in
the order of the returned samples (``build_dataset(name, root)[i]`` ↔ ``samples[i]``).

Where an encoding cannot represent a value (e.g. FallingThings depth beyond 6.55 m), the pixel is written with
the encoding's invalid marker, as the real datasets do.
"""

from __future__ import annotations

import gzip
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from las2.data import formats
from las2.data.synthetic import render_pair, sample_seed

__all__ = ["write_fake_dataset", "FAKE_CAMERAS", "fake_dataset_names"]

#: Cameras used for the depth-encoded fakes: focal px and baseline (m, or the unit of the stored depth).
FAKE_CAMERAS: dict[str, dict[str, float]] = {
    "fallingthings": {"fx": 100.0, "baseline": 0.06},
    "vkitti2": {"fx": 100.0, "baseline": 0.5},
    "tartanair": {"fx": 320.0, "baseline": 0.25},
    "dynamic-replica": {"fx": 60.0, "baseline": 0.1},
}

Sample = dict[str, Any]


def _img(path: Path, arr: np.ndarray) -> None:
    formats.write_image(path, arr)


def _sceneflow(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        for pass_dir in ("frames_cleanpass", "frames_finalpass"):
            base = root / "FlyingThings3D" / pass_dir / "TRAIN" / "A" / "0000"
            _img(base / "left" / f"{i:04d}.png", s["left"])
            _img(base / "right" / f"{i:04d}.png", s["right"])
        gt = root / "FlyingThings3D" / "disparity" / "TRAIN" / "A" / "0000"
        formats.write_pfm(gt / "left" / f"{i:04d}.pfm", s["disparity"])
        formats.write_pfm(gt / "right" / f"{i:04d}.pfm", s["disparity_right"])


def _fallingthings(root: Path, samples: list[Sample]) -> None:
    cam = FAKE_CAMERAS["fallingthings"]
    d = root / "fat" / "mixed" / "kitchen_0"
    d.mkdir(parents=True, exist_ok=True)
    h, w = samples[0]["left"].shape[:2]
    settings = {"camera_settings": [{"name": "Left", "intrinsic_settings": {
        "fx": cam["fx"], "fy": cam["fx"], "cx": w / 2, "cy": h / 2, "s": 0}}]}  # fmt: skip
    (d / "_camera_settings.json").write_text(json.dumps(settings))
    for i, s in enumerate(samples):
        _img(d / f"{i:06d}.left.jpg", s["left"])
        _img(d / f"{i:06d}.right.jpg", s["right"])
        formats.write_disparity(d / f"{i:06d}.left.depth.png", s["disparity"], "fallingthings", **cam)


def _fsd(root: Path, samples: list[Sample]) -> None:
    d = root / "manipulation_v5_realistic_kitchen_2500_1" / "dataset" / "data"
    for i, s in enumerate(samples):
        _img(d / "left" / "rgb" / f"{i:04d}.jpg", s["left"])
        _img(d / "right" / "rgb" / f"{i:04d}.jpg", s["right"])
        formats.write_disparity(d / "left" / "disparity" / f"{i:04d}.png", s["disparity"], "fsd")


def _crestereo(root: Path, samples: list[Sample]) -> None:
    d = root / "tree"
    for i, s in enumerate(samples):
        uid = f"{i:04d}"
        _img(d / f"{uid}_left.jpg", s["left"])
        _img(d / f"{uid}_right.jpg", s["right"])
        formats.write_disparity(d / f"{uid}_left.disp.png", s["disparity"], "crestereo")
        formats.write_disparity(d / f"{uid}_right.disp.png", s["disparity_right"], "crestereo")


def _vkitti2(root: Path, samples: list[Sample]) -> None:
    cam = FAKE_CAMERAS["vkitti2"]
    h, w = samples[0]["left"].shape[:2]
    scene = Path("Scene01") / "clone"
    rgb = root / "vkitti_2.0.3_rgb" / scene / "frames" / "rgb"
    depth = root / "vkitti_2.0.3_depth" / scene / "frames" / "depth" / "Camera_0"
    textgt = root / "vkitti_2.0.3_textgt" / scene
    textgt.mkdir(parents=True, exist_ok=True)
    intr = ["frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"]
    extr = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
    for i, s in enumerate(samples):
        _img(rgb / "Camera_0" / f"rgb_{i:05d}.jpg", s["left"])
        _img(rgb / "Camera_1" / f"rgb_{i:05d}.jpg", s["right"])
        formats.write_disparity(depth / f"depth_{i:05d}.png", s["disparity"], "vkitti2", **cam)
        for c, tx in ((0, 0.0), (1, -cam["baseline"])):  # world-to-camera; right centre at +B along x
            intr.append(f"{i} {c} {cam['fx']} {cam['fx']} {w / 2} {h / 2}")
            extr.append(f"{i} {c} 1 0 0 {tx} 0 1 0 0 0 0 1 0 0 0 0 1")
    (textgt / "intrinsic.txt").write_text("\n".join(intr) + "\n")
    (textgt / "extrinsic.txt").write_text("\n".join(extr) + "\n")


def _tartanair(root: Path, samples: list[Sample]) -> None:
    cam = FAKE_CAMERAS["tartanair"]
    d = root / "abandonedfactory" / "Easy" / "P000"
    for i, s in enumerate(samples):
        _img(d / "image_left" / f"{i:06d}_left.png", s["left"])
        _img(d / "image_right" / f"{i:06d}_right.png", s["right"])
        formats.write_disparity(d / "depth_left" / f"{i:06d}_left_depth.npy", s["disparity"], "tartanair", **cam)


def _dynamic_replica(root: Path, samples: list[Sample]) -> None:
    cam = FAKE_CAMERAS["dynamic-replica"]
    split = root / "train"
    h, w = samples[0]["left"].shape[:2]
    f_ndc = cam["fx"] / (min(w, h) / 2.0)  # ndc_isotropic
    frames = []
    for i, s in enumerate(samples):
        for view, img, tx in (("left", s["left"], 0.0), ("right", s["right"], cam["baseline"])):
            rel_img = f"seq_a/images/{view}_{i:06d}.png"
            rel_depth = f"seq_a/depths/{view}_{i:06d}.geometric.png"
            _img(split / rel_img, img)
            if view == "left":
                formats.write_disparity(split / rel_depth, s["disparity"], "dynamic-replica",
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


def _flickr1024(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        _img(root / "Train" / f"{i + 1:04d}_L.png", s["left"])
        _img(root / "Train" / f"{i + 1:04d}_R.png", s["right"])


def _instereo2k(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        d = root / "train" / "part1" / f"{i:06d}"
        _img(d / "left.png", s["left"])
        _img(d / "right.png", s["right"])
        formats.write_disparity(d / "left_disp.png", s["disparity"], "instereo2k")


def _holopix50k(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        _img(root / "train" / "left" / f"{i:06d}_left.jpg", s["left"])
        _img(root / "train" / "right" / f"{i:06d}_right.jpg", s["right"])


_DS_SEQ = "2018-07-09-16-11-56"


def _kitti_calib_text(fx: float, cx: float, cy: float, baseline: float) -> str:
    p2 = f"{fx} 0 {cx} 0 0 {fx} {cy} 0 0 0 1 0"
    p3 = f"{fx} 0 {cx} {-fx * baseline} 0 {fx} {cy} 0 0 0 1 0"
    return f"P_rect_02: {p2}\nP_rect_03: {p3}\nS_rect_02: 1 1\ncalib_time: 09-Jan-2012 13:57:47\n"


def _drivingstereo(root: Path, samples: list[Sample]) -> None:
    h, w = samples[0]["left"].shape[:2]
    for i, s in enumerate(samples):
        stem = f"{_DS_SEQ}_{_DS_SEQ}-{i:03d}"
        _img(root / "train-left-image" / _DS_SEQ / f"{stem}.jpg", s["left"])
        _img(root / "train-right-image" / _DS_SEQ / f"{stem}.jpg", s["right"])
        formats.write_disparity(root / "train-disparity-map" / _DS_SEQ / f"{stem}.png", s["disparity"],
                                "drivingstereo-half")  # fmt: skip
    calib = root / "half-image-calib" / f"{_DS_SEQ}.txt"
    calib.parent.mkdir(parents=True, exist_ok=True)
    calib.write_text(_kitti_calib_text(100.0, w / 2, h / 2, 0.54))


def _southkensv(root: Path, samples: list[Sample]) -> None:
    h, w = samples[0]["left"].shape[:2]
    seq = root / "indoor" / "seq_0"
    for i, s in enumerate(samples):
        _img(seq / "images" / "left" / f"{i:06d}.png", s["left"])
        _img(seq / "images" / "right" / f"{i:06d}.png", s["right"])
    (seq / "camera.txt").write_text(
        f"Intrinsic: [[100.0, 0.0, {w / 2}],\n [0.0, 100.0, {h / 2}],\n [0.0, 0.0, 1.0]]\n"
        + "".join(f"Frame {i}: Pose: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n" for i in range(len(samples)))
    )


def _uasol(root: Path, samples: list[Sample]) -> None:
    seq = root / "seq_0"
    data = []
    for i, s in enumerate(samples):
        _img(seq / "Images" / f"left_{i:04d}.png", s["left"])
        _img(seq / "Images" / f"right_{i:04d}.png", s["right"])
        depth_mm = formats.disparity_to_depth(s["disparity"], 100.0 * 120.0)  # fx 100 px, B 120 mm
        raw = np.where(np.isfinite(depth_mm), np.clip(np.rint(depth_mm), 0, 65535), 0).astype(np.uint16)
        formats.write_png_uint16(seq / "Images" / f"depth_{i:04d}.png", raw)
        data.append({"color_frame_left": f"left_{i:04d}", "color_frame_right": f"right_{i:04d}",
                     "depth_frame": f"depth_{i:04d}", "m": np.eye(4).tolist()})  # fmt: skip
    (seq / "complete.json").write_text(json.dumps({"Data": data}))


def _kitti(root: Path, samples: list[Sample], left: str, right: str, occ: str, noc: str, calib: str) -> None:
    h, w = samples[0]["left"].shape[:2]
    t = root / "training"
    for i, s in enumerate(samples):
        name = f"{i:06d}_10.png"
        _img(t / left / name, s["left"])
        _img(t / right / name, s["right"])
        formats.write_disparity(t / occ / name, s["disparity"], "kitti", valid=s["valid"])
        formats.write_disparity(t / noc / name, s["disparity"], "kitti", valid=s["valid"] & s["nonocc"])
        cp = t / calib / f"{i:06d}.txt"
        cp.parent.mkdir(parents=True, exist_ok=True)
        cp.write_text(_kitti_calib_text(100.0, w / 2, h / 2, 0.54))


def _sparse_valid(s: Sample, frac: float = 0.1) -> np.ndarray:
    """A deterministic ~``frac`` share of pixels without ground truth (to exercise +inf markers)."""
    rng = np.random.default_rng(int(s["meta"]["seed"]) & 0xFFFFFFFF)
    return s["valid"] & (rng.random(s["valid"].shape) >= frac)


def _mb_calib(s: Sample) -> dict[str, Any]:
    h, w = s["left"].shape[:2]
    k = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    d = s["disparity"]
    return {"cam0": k, "cam1": k, "doffs": 0, "baseline": 100.0, "width": w, "height": h,
            "ndisp": int(np.ceil(s["meta"]["max_disparity"])), "isint": 0,
            "vmin": int(np.floor(d.min())), "vmax": int(np.ceil(d.max())), "dyavg": 0, "dymax": 0}  # fmt: skip


def _nocc_mask(s: Sample, valid: np.ndarray) -> np.ndarray:
    return np.where(valid, np.where(s["nonocc"], 255, 128), 0).astype(np.uint8)


def _eth3d(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        scene = f"scene_{i:02d}"
        d, g = root / "two_view_training" / scene, root / "two_view_training_gt" / scene
        _img(d / "im0.png", s["left"])
        _img(d / "im1.png", s["right"])
        formats.write_calib(d / "calib.txt", _mb_calib(s))
        valid = _sparse_valid(s)
        formats.write_disparity(g / "disp0GT.pfm", s["disparity"], "pfm", valid=valid)
        _img(g / "mask0nocc.png", _nocc_mask(s, valid))


def _middlebury(root: Path, samples: list[Sample], resolution: str) -> None:
    for i, s in enumerate(samples):
        d = root / "MiddEval3" / f"training{resolution}" / f"Scene{i:02d}"
        _img(d / "im0.png", s["left"])
        _img(d / "im1.png", s["right"])
        formats.write_calib(d / "calib.txt", _mb_calib(s))
        valid = _sparse_valid(s)
        formats.write_disparity(d / "disp0GT.pfm", s["disparity"], "pfm", valid=valid)
        _img(d / "mask0nocc.png", _nocc_mask(s, valid))


def _drivingstereo_weather(root: Path, samples: list[Sample]) -> None:
    d = root / "sunny" / "sunny"  # the archives often unzip one level deeper
    for i, s in enumerate(samples):
        stem = f"{_DS_SEQ}_{_DS_SEQ}-{i:03d}"
        _img(d / "left-image-full-size" / f"{stem}.png", s["left"])
        _img(d / "right-image-full-size" / f"{stem}.png", s["right"])
        formats.write_disparity(d / "disparity-map-full-size" / f"{stem}.png", s["disparity"], "drivingstereo-full")


def _folder(root: Path, samples: list[Sample]) -> None:
    for i, s in enumerate(samples):
        d = root / f"pair_{i:03d}"
        _img(d / "im0.png", s["left"])
        _img(d / "im1.png", s["right"])
        formats.write_disparity(d / "disp0GT.pfm", s["disparity"], "pfm", valid=s["valid"])
        _img(d / "mask0nocc.png", _nocc_mask(s, s["valid"]))
        formats.write_calib(d / "calib.txt", _mb_calib(s))


_WRITERS: dict[str, Callable[[Path, list[Sample]], None]] = {
    "sceneflow": _sceneflow,
    "fallingthings": _fallingthings,
    "fsd": _fsd,
    "crestereo": _crestereo,
    "vkitti2": _vkitti2,
    "tartanair": _tartanair,
    "dynamic-replica": _dynamic_replica,
    "flickr1024": _flickr1024,
    "instereo2k": _instereo2k,
    "holopix50k": _holopix50k,
    "drivingstereo": _drivingstereo,
    "southkensv": _southkensv,
    "uasol": _uasol,
    "kitti2012": lambda r, s: _kitti(r, s, "colored_0", "colored_1", "disp_occ", "disp_noc", "calib"),
    "kitti2015": lambda r, s: _kitti(r, s, "image_2", "image_3", "disp_occ_0", "disp_noc_0", "calib_cam_to_cam"),
    "eth3d": _eth3d,
    "middlebury": lambda r, s: _middlebury(r, s, "H"),
    "middlebury-f": lambda r, s: _middlebury(r, s, "F"),
    "middlebury-h": lambda r, s: _middlebury(r, s, "H"),
    "middlebury-q": lambda r, s: _middlebury(r, s, "Q"),
    "drivingstereo-weather": _drivingstereo_weather,
    "folder": _folder,
}


def fake_dataset_names() -> list[str]:
    """Dataset names :func:`write_fake_dataset` can write (all of ``list_datasets()``)."""
    return list(_WRITERS)


def write_fake_dataset(
    name: str,
    root: str | os.PathLike,
    num_samples: int = 2,
    height: int = 48,
    width: int = 96,
    seed: int = 0,
    **render_kwargs: Any,
) -> list[Sample]:
    """Render ``num_samples`` pairs and write them under ``root`` in the layout of dataset ``name``.

    Returns:
        the rendered samples (with exact ground truth, before any encoding), in record order.
    """
    if name not in _WRITERS:
        raise ValueError(f"no fake writer for {name!r}; known: {', '.join(_WRITERS)}")
    samples = [
        render_pair(sample_seed(seed, i), height, width, return_right_disparity=True, **render_kwargs)
        for i in range(num_samples)
    ]
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    _WRITERS[name](root, samples)
    return samples
