"""Stage-3 pseudo-labels: run a teacher over unlabeled pairs and write disparity plus validity masks.

Teachers (:func:`make_teacher`):

- any object with ``predict(left, right)`` returning something with ``.disparity`` (float32 H×W px):
  :class:`las2.StereoMatcher` with any LAS2 model and weights, :class:`las2.inference.sgbm.SGBMMatcher`, …;
  the right-view disparity comes from the **horizontal-flip trick**: ``D_R = flip(T(flip(R), flip(L)))``
  (mirroring both views and swapping them turns the right view into a left view with positive disparities);
- a folder of disparities another program wrote (e.g. FoundationStereo): ``DIR/<name>/disp0.<ext>`` or
  ``DIR/<name>.<ext>`` for the left view and, optionally, ``disp1.<ext>`` / ``<name>_right.<ext>`` for the right
  view, with ``<ext>`` one of ``pfm``, ``npy`` (float px) or ``png`` (uint16, value / ``png_scale``, 256 by
  default). Without a right disparity M_LR cannot be computed and keeps every pixel (reported as such).

Output per pair ``<out>/<name>/``: ``disp0.pfm`` (or ``disp0.png``, uint16 ×256) left disparity, ``disp1.*`` right
disparity when known, ``mask0.png`` the final mask (255 = kept: finite, positive, M_LR ∧ M_edge ∧ M_sky) and
``mask0_lr.png``, ``mask0_edge.png``, ``mask0_sky.png``. ``<out>/pseudo_labels.json`` lists, per pair, its
index in the pair dataset, its folder name and the kept-pixel fraction of every mask, plus the means;
``<out>/pseudo_labels.tsv`` has the same table. ``<name>`` is the pair's ``meta['name']`` (made unique with
the index when two pairs share it).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import DatasetError, InputError
from las2.train import masks as M

MASK_NAMES = ("lr", "edge", "sky", "final")
EDGE_MASKS = ("image", "disparity", "none")
"""``edge`` choices of :func:`compute_masks`: the paper's M_edge (``image``, for network teachers that blur
depth edges), :func:`las2.train.masks.disparity_edge_mask` (``disparity``), or no edge mask (``none``)."""
_DISP_EXTS = (".pfm", ".npy", ".png")


def sample_name(sample: dict[str, Any], index: int) -> str:
    """A file-system safe name for a sample: ``meta['name']``, else ``meta['scene']``, else the index."""
    meta = sample.get("meta") or {}
    name = str(meta.get("name") or meta.get("scene") or f"{index:06d}")
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or f"{index:06d}"


# ----------------------------------------------------------------------------------------------- teachers
class MatcherTeacher:
    """Left and right disparities from a ``predict(left, right)`` matcher (right view by the flip trick)."""

    def __init__(self, matcher: Any, right_view: bool = True) -> None:
        self.matcher, self.right_view = matcher, right_view

    def __call__(self, left: np.ndarray, right: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray | None]:
        d_left = np.asarray(self.matcher.predict(left, right).disparity, dtype=np.float32)
        if not self.right_view:
            return d_left, None
        flipped = self.matcher.predict(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]))
        d_right = np.ascontiguousarray(np.asarray(flipped.disparity, dtype=np.float32)[:, ::-1])
        return d_left, d_right


class FolderTeacher:
    """Precomputed disparities from another program (see the module docstring for the layout)."""

    def __init__(self, root: str | Path, png_scale: float = 256.0) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(f"teacher folder not found: {self.root}")
        self.png_scale = float(png_scale)

    def _find(self, name: str, right: bool) -> Path | None:
        stems = [self.root / name / ("disp1" if right else "disp0"), self.root / (f"{name}_right" if right else name)]
        for stem in stems:
            for ext in _DISP_EXTS:
                path = stem.with_name(stem.name + ext)
                if path.is_file():
                    return path
        return None

    def _read(self, path: Path) -> np.ndarray:
        from las2.data import formats

        if path.suffix == ".pfm":
            disp = formats.read_pfm(path)
        elif path.suffix == ".npy":
            disp = np.load(path).astype(np.float32)
        else:
            raw = formats.read_png_uint16(path).astype(np.float32)
            disp = np.where(raw > 0, raw / self.png_scale, np.nan).astype(np.float32)
        if disp.ndim != 2:
            raise DatasetError(f"teacher disparity {path} is not a single-channel H×W map")
        return disp

    def __call__(self, left: np.ndarray, right: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray | None]:
        path = self._find(name, right=False)
        if path is None:
            raise DatasetError(f"no teacher disparity for {name!r} in {self.root} (expected {name}/disp0.pfm|npy|png)")
        d_left = self._read(path)
        if d_left.shape != left.shape[:2]:
            raise DatasetError(f"teacher disparity {path} is {d_left.shape}, image is {left.shape[:2]}")
        rpath = self._find(name, right=True)
        return d_left, (self._read(rpath) if rpath is not None else None)


def make_teacher(
    teacher: str | Any, weights: str | None = None, device: str = "cpu", png_scale: float = 256.0
) -> Callable[[np.ndarray, np.ndarray, str], tuple[np.ndarray, np.ndarray | None]]:
    """Build a teacher callable ``(left, right, name) -> (D_L, D_R | None)``.

    ``teacher``: a matcher object; a folder of disparities; ``sgbm``; a ``las2 train`` checkpoint (``.pt``,
    the model is rebuilt from its stored configuration); or a model name (``las2-s`` … ``las2-h``) with
    ``weights``.
    """
    if not isinstance(teacher, str | Path):
        if not hasattr(teacher, "predict"):
            raise InputError(f"a teacher object needs a predict(left, right) method, got {type(teacher).__name__}")
        return MatcherTeacher(teacher)
    text = str(teacher)
    path = Path(text)
    if path.is_dir():
        return FolderTeacher(path, png_scale)
    from las2.inference.classical import is_classical
    from las2.inference.matchers import build_matcher

    if is_classical(text):
        return MatcherTeacher(build_matcher(text, weights=weights, device="cpu"))

    if path.suffix in (".pt", ".pth") and path.is_file():
        from las2.models.weights import load_checkpoint_file
        from las2.train.checkpoint import FORMAT

        obj = load_checkpoint_file(path)
        if isinstance(obj, dict) and obj.get("format") == FORMAT:
            import yaml

            from las2.train.build import build_model, load_state_strict
            from las2.train.config import config_from_dict

            section = config_from_dict(yaml.safe_load(obj["config"])).model
            section.weights = section.init_from = section.backbone_weights = None
            model = build_model(section)
            load_state_strict(model, obj["model"], str(path))
            return MatcherTeacher(build_matcher(model.eval(), device=device))
    if path.suffix in (".pt", ".pth", ".safetensors", ".bin") and path.is_file():  # e.g. the authors' LAS2_M.pth
        if weights is not None:
            raise InputError(f"--teacher {path} is a checkpoint already; drop --weights")
        return MatcherTeacher(build_matcher(weights=path, device=device))  # the variant is read from the file
    if weights is None:
        raise InputError(
            f"teacher {text!r} needs weights (--weights PATH, or --weights default for the weights shipped with las2);"
            " a randomly initialised teacher would write meaningless labels"
        )
    return MatcherTeacher(build_matcher(text, weights=weights, device=device))


# ----------------------------------------------------------------------------------------------- masks
def _read_sky(sky_dir: Path, name: str, shape: tuple[int, int]) -> np.ndarray:
    """User sky mask: ``sky_dir/<name>.png`` or ``sky_dir/<name>/sky.png``; non-zero = sky. Returns keep-mask."""
    from las2.data import formats

    for path in (sky_dir / f"{name}.png", sky_dir / name / "sky.png"):
        if path.is_file():
            sky = formats.read_mask_png(path) > 0
            if sky.shape != shape:
                raise DatasetError(f"sky mask {path} is {sky.shape}, image is {shape}")
            return ~sky
    raise DatasetError(f"no sky mask for {name!r} in {sky_dir} (expected {name}.png or {name}/sky.png)")


def compute_masks(
    left: np.ndarray,
    d_left: np.ndarray,
    d_right: np.ndarray | None,
    *,
    sky: str | Path | np.ndarray | None = "heuristic",
    name: str = "",
    lr_threshold: float = 1.0,
    percentile: float = 90.0,
    erosion: int = 3,
    edge: str = "image",
) -> dict[str, np.ndarray]:
    """The masks of one pair (bool H×W, True = kept): ``lr``, ``edge``, ``sky`` and ``final``.

    ``sky``: ``"heuristic"`` (:func:`las2.train.masks.sky_mask_heuristic`), ``"none"``/None (keep all), a
    folder of user sky masks, or a bool H×W *sky* array. ``edge``: one of :data:`EDGE_MASKS`.
    ``final = finite ∧ D_L > 0 ∧ lr ∧ edge ∧ sky``.
    """
    shape = d_left.shape
    lr = M.lr_consistency_mask(d_left, d_right, lr_threshold) if d_right is not None else np.ones(shape, bool)
    if edge == "image":
        edge_keep = M.edge_mask(d_left, left, percentile, erosion)
    elif edge == "disparity":
        edge_keep = M.disparity_edge_mask(d_left, percentile, erosion)
    elif edge == "none":
        edge_keep = np.ones(shape, bool)
    else:
        raise InputError(f"unknown edge mask {edge!r}; choose one of: {', '.join(EDGE_MASKS)}")
    if isinstance(sky, np.ndarray):
        keep_sky = ~sky.astype(bool)
    elif sky is None or str(sky) == "none":
        keep_sky = np.ones(shape, bool)
    elif str(sky) == "heuristic":
        keep_sky = M.sky_mask_heuristic(left, d_left)
    else:
        keep_sky = _read_sky(Path(sky), name, shape)
    with np.errstate(invalid="ignore"):
        base = np.isfinite(d_left) & (d_left > 0)
    return {"lr": lr, "edge": edge_keep, "sky": keep_sky, "final": base & lr & edge_keep & keep_sky}


# ----------------------------------------------------------------------------------------------- driver
@dataclass
class PseudoLabelReport:
    """Kept-pixel fractions (0..1) per pair and their means over pairs; ``lr_available`` per pair."""

    rows: list[dict[str, Any]] = field(default_factory=list)

    def means(self) -> dict[str, float]:
        if not self.rows:
            return {k: float("nan") for k in MASK_NAMES}
        return {k: float(np.mean([r[k] for r in self.rows])) for k in MASK_NAMES}

    def to_dict(self) -> dict[str, Any]:
        return {"pairs": len(self.rows), "mean_kept_fraction": self.means(), "rows": self.rows}


def write_disparity_file(path_stem: Path, disp: np.ndarray, fmt: str) -> Path:
    """Write a disparity as ``<stem>.pfm`` (float32) or ``<stem>.png`` (uint16, value = round(d × 256), 0 =
    invalid; values above 255.99 px are clipped). Returns the path."""
    from las2.data import formats

    if fmt == "pfm":
        path = path_stem.with_suffix(".pfm")
        formats.write_pfm(path, np.where(np.isfinite(disp), disp, np.inf).astype(np.float32))
    elif fmt == "png16":
        path = path_stem.with_suffix(".png")
        valid = np.isfinite(disp) & (disp > 0)
        raw = np.clip(np.round(np.where(valid, disp, 0) * 256.0), 0, 65535).astype(np.uint16)
        formats.write_png_uint16(path, raw)
    else:
        raise InputError(f"unknown disparity format {fmt!r}; use pfm or png16")
    return path


def generate_pseudo_labels(
    pairs: Iterable[dict[str, Any]],
    teacher: Callable[[np.ndarray, np.ndarray, str], tuple[np.ndarray, np.ndarray | None]],
    out_dir: str | Path,
    *,
    sky: str | Path | None = "heuristic",
    fmt: str = "pfm",
    lr_threshold: float = 1.0,
    percentile: float = 90.0,
    erosion: int = 3,
    edge: str = "image",
    progress: bool = True,
    limit: int | None = None,
) -> PseudoLabelReport:
    """Label every pair of ``pairs`` (sample dicts with ``left``/``right`` uint8 H×W×3) and write the files.

    ``sky``, ``lr_threshold``, ``percentile``, ``erosion`` and ``edge`` go to :func:`compute_masks`; they are
    recorded in ``pseudo_labels.json`` (``policy``)."""
    from tqdm.auto import tqdm

    from las2.data import formats

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = PseudoLabelReport()
    total = len(pairs) if hasattr(pairs, "__len__") else None  # type: ignore[arg-type]
    if limit is not None and total is not None:
        total = min(total, limit)
    bar = tqdm(total=total, desc="pseudo-label", unit="pair", disable=not progress)
    try:
        used: set[str] = set()
        for index, sample in enumerate(pairs):
            if limit is not None and index >= limit:
                break
            name = sample_name(sample, index)
            if name in used:  # keep folder names unique; the index file maps pairs to folders
                name = f"{name}_{index:06d}"
            used.add(name)
            left, right = np.asarray(sample["left"]), np.asarray(sample["right"])
            d_left, d_right = teacher(left, right, name)
            masks = compute_masks(
                left,
                d_left,
                d_right,
                sky=sky,
                name=name,
                lr_threshold=lr_threshold,
                percentile=percentile,
                erosion=erosion,
                edge=edge,
            )
            folder = out / name
            folder.mkdir(parents=True, exist_ok=True)
            write_disparity_file(folder / "disp0", d_left, fmt)
            if d_right is not None:
                write_disparity_file(folder / "disp1", d_right, fmt)
            formats.write_image(folder / "mask0.png", masks["final"].astype(np.uint8) * 255)
            for key in ("lr", "edge", "sky"):
                formats.write_image(folder / f"mask0_{key}.png", masks[key].astype(np.uint8) * 255)
            row = {"index": index, "name": name, "height": int(d_left.shape[0]), "width": int(d_left.shape[1])}
            row.update({k: M.kept_fraction(masks[k]) for k in MASK_NAMES})
            row["lr_available"] = d_right is not None
            report.rows.append(row)
            bar.update(1)
            bar.set_postfix(kept=f"{row['final']:.2f}")
    finally:
        bar.close()
    policy = {"edge": edge, "lr_threshold": lr_threshold, "percentile": percentile, "erosion": erosion}
    policy["sky"] = str(sky)
    (out / "pseudo_labels.json").write_text(
        json.dumps({**report.to_dict(), "policy": policy}, indent=2), encoding="utf-8"
    )
    lines = ["name\t" + "\t".join(MASK_NAMES)]
    lines += [r["name"] + "\t" + "\t".join(f"{r[k]:.4f}" for k in MASK_NAMES) for r in report.rows]
    lines.append("MEAN\t" + "\t".join(f"{v:.4f}" for v in report.means().values()))
    (out / "pseudo_labels.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return report


DEFAULT_POLICY = {"edge": "image", "lr_threshold": 1.0, "percentile": 90.0, "erosion": 3, "sky": "heuristic"}
"""The mask options :func:`generate_pseudo_labels` uses by default (the paper's masks)."""


def check_label_policy(labels: str | Path, policy: dict[str, Any]) -> None:
    """Refuse a label folder whose recorded mask options (``pseudo_labels.json``'s ``policy``; folders without
    one were written with :data:`DEFAULT_POLICY`) differ from the options in ``policy``."""
    unknown = set(policy) - set(DEFAULT_POLICY)
    if unknown:
        raise InputError(f"unknown label_policy option(s) {sorted(unknown)}; known: {', '.join(DEFAULT_POLICY)}")
    path = Path(labels) / "pseudo_labels.json"
    recorded = dict(DEFAULT_POLICY)
    if path.is_file():
        try:
            recorded.update(json.loads(path.read_text(encoding="utf-8")).get("policy") or {})
        except ValueError as exc:
            raise DatasetError(f"cannot read {path}: {exc}") from None
    wanted = {**DEFAULT_POLICY, **policy}
    differ = {k: (recorded[k], wanted[k]) for k in wanted if not _same_option(recorded[k], wanted[k])}
    if differ:
        said = ", ".join(f"{k} {a!r} (asked {b!r})" for k, (a, b) in differ.items())
        raise DatasetError(f"{labels} was labelled with other mask options: {said}; choose another labels folder")


def _same_option(a: Any, b: Any) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def read_label_index(labels: str | Path) -> dict[int, str]:
    """``pair index → label folder name`` from ``pseudo_labels.json`` (empty when the file is absent)."""
    path = Path(labels) / "pseudo_labels.json"
    if not path.is_file():
        return {}
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))["rows"]
        return {int(r["index"]): str(r["name"]) for r in rows}
    except (ValueError, KeyError, TypeError) as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from None


def read_pseudo_label(folder: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``disp0.pfm|png`` and ``mask0.png`` of one pair: ``(disparity float32 H×W px, keep bool H×W)``."""
    from las2.data import formats

    folder = Path(folder)
    if (folder / "disp0.pfm").is_file():
        disp = formats.read_pfm(folder / "disp0.pfm")
    elif (folder / "disp0.png").is_file():
        disp = formats.read_png_uint16(folder / "disp0.png").astype(np.float32) / 256.0
    else:
        raise DatasetError(f"no disp0.pfm or disp0.png in {folder}")
    if not (folder / "mask0.png").is_file():
        raise DatasetError(f"no mask0.png in {folder}")
    keep = formats.read_mask_png(folder / "mask0.png") > 127
    if keep.shape != disp.shape:
        raise DatasetError(f"{folder}: mask {keep.shape} and disparity {disp.shape} differ in size")
    keep &= np.isfinite(disp) & (disp > 0)
    return np.where(keep, disp, 0.0).astype(np.float32), keep
