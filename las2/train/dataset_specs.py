"""Dataset specs of the training configs → datasets and per-stage transforms (on top of :mod:`las2.data`).

A spec is a mapping ``{name, root, repeat, label, protocol, …options}``:

- ``name: synthetic`` → :class:`las2.data.synthetic.SyntheticStereoDataset` (options ``num_samples``,
  ``height``, ``width``, ``seed`` and :func:`las2.data.synthetic.render_pair` keywords);
- ``name: pseudo`` → :class:`PseudoLabelDataset`: the pairs of ``root`` (read with the ``folder`` dataset,
  or ``pairs: <dataset name>``) plus the ``las2 pseudo-label`` output in ``labels``; with ``teacher: sgbm`` (or
  any ``las2 pseudo-label --teacher`` value) missing labels are written first (:func:`label_if_missing`), with
  the mask options of ``label_policy`` (e.g. ``{edge: none}``; a folder labelled otherwise is refused);
  ``cache: true`` keeps the decoded pairs in memory;
- anything else → :func:`las2.data.build_dataset` ``(name, root, **options)``.

``repeat`` (training only) repeats a dataset in the mixture; ``label`` names a validation set in the logs;
``protocol`` picks the :mod:`las2.eval.protocol` used to score it (default: EPE / bad-1 / bad-3 per image).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import DatasetError, InputError
from las2.train.batches import BatchStream, KeyedDataset, MixedDataset
from las2.train.config import TrainConfig, expand_path

_SPEC_KEYS = ("name", "root", "repeat", "label", "protocol")


class PseudoLabelDataset:
    """Unlabeled pairs with teacher pseudo-labels: ``disparity`` = the teacher's left disparity, ``valid`` =
    its ``mask0.png`` (M = M_LR ∧ M_edge ∧ M_sky).

    ``pairs``: the pair dataset ``las2 pseudo-label`` read; ``labels``: its output folder. The pairs listed in
    ``labels/pseudo_labels.json`` are used (so a partial ``--limit`` run trains on the labelled ones); without
    that file every pair is used with its ``meta['name']`` as folder name. ``cache``: keep every decoded pair
    and label in memory after its first use (each data-loader worker holds its own copy; for small real sets,
    where PNG decoding is most of a sample's cost).
    """

    def __init__(self, pairs: Any, labels: str | Path, cache: bool = False) -> None:
        from las2.train.pseudo_label import read_label_index, sample_name

        self.pairs, self.labels = pairs, Path(labels)
        self.cache: dict[int, dict[str, Any]] | None = {} if cache else None
        if not self.labels.is_dir():
            raise DatasetError(f"pseudo-label folder not found: {self.labels} (run `las2 pseudo-label` first)")
        index = read_label_index(self.labels)
        if index and max(index) >= len(pairs):
            raise DatasetError(
                f"{self.labels} labels pair {max(index)} but {len(pairs)} pairs were found: wrong root or reader?"
            )
        self.items = sorted(index.items()) if index else [(i, None) for i in range(len(pairs))]
        self._name = sample_name

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if self.cache is None:
            return self._load(index)
        if index not in self.cache:
            self.cache[index] = self._load(index)
        sample = self.cache[index]  # fresh arrays: the augmentation may modify what it is given
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in sample.items()}

    def _load(self, index: int) -> dict[str, Any]:
        from las2.train.pseudo_label import read_pseudo_label

        pair_index, name = self.items[index]
        sample = dict(self.pairs[pair_index])
        own = self._name(sample, pair_index)
        if name is not None and name != own and name != f"{own}_{pair_index:06d}":
            raise DatasetError(
                f"{self.labels}: pair {pair_index} is {own!r} but its label folder is {name!r}; the pair folder"
                " changed since `las2 pseudo-label` ran (label it again)"
            )
        disp, keep = read_pseudo_label(self.labels / (name or own))
        if disp.shape != np.asarray(sample["left"]).shape[:2]:
            raise DatasetError(
                f"pseudo-label of pair {pair_index} is {disp.shape}, image is {sample['left'].shape[:2]}"
            )
        meta = dict(sample.get("meta") or {})
        meta["pseudo_label"] = True  # the losses for unlabeled pixels apply to these samples
        sample.update(disparity=disp, valid=keep, nonocc=None, meta=meta)
        return sample


def label_if_missing(pairs: Any, labels: str | Path, teacher: str, policy: dict[str, Any] | None = None) -> bool:
    """Write ``las2 pseudo-label`` output for ``pairs`` into ``labels`` with ``teacher`` (``sgbm``, a model
    checkpoint, …) unless the folder already holds a label index covering every pair. Returns True if it labelled.

    ``policy``: mask options of :func:`las2.train.pseudo_label.generate_pseudo_labels` (``edge``,
    ``lr_threshold``, ``percentile``, ``erosion``, ``sky``); a folder written with another policy is refused.
    The labels are written to a temporary sibling folder and renamed into place, so an interrupted run or a
    second process labelling at the same time never leaves a half-written folder behind.
    """
    import os
    import shutil
    import tempfile

    from las2.train.pseudo_label import check_label_policy, generate_pseudo_labels, make_teacher, read_label_index

    target = Path(labels)
    policy = dict(policy or {})
    if target.is_dir() and len(read_label_index(target)) >= len(pairs):
        check_label_policy(target, policy)
        return False
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        generate_pseudo_labels(pairs, make_teacher(teacher), tmp, progress=False, **policy)
        if target.is_dir():
            shutil.rmtree(target)
        try:
            os.replace(tmp, target)
        except OSError:  # another process finished first: keep its folder
            if not (target.is_dir() and len(read_label_index(target)) >= len(pairs)):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return True


def build_dataset_from_spec(spec: dict[str, Any]) -> Any:
    """Instantiate one dataset spec (see the module docstring). ``root`` and ``labels`` expand ``~``/``$VAR``."""
    spec = dict(spec)
    name = str(spec.pop("name"))
    root = expand_path(spec.pop("root", None))
    if "labels" in spec:
        spec["labels"] = expand_path(spec["labels"])
    for key in _SPEC_KEYS[2:]:
        spec.pop(key, None)
    from las2.data import build_dataset

    return build_dataset(str(name), root, **spec)


def pseudo_dataset(
    root: str | Path | None,
    labels: str | Path | None = None,
    teacher: str | None = None,
    label_policy: dict[str, Any] | None = None,
    cache: bool = False,
    pairs: str = "folder",
    **reader_options: Any,
) -> PseudoLabelDataset:
    """The ``pseudo`` dataset record's factory: the pairs under ``root`` (dataset ``pairs``) with the
    ``las2 pseudo-label`` output in ``labels``, written first by ``teacher`` with ``label_policy`` where missing."""
    from las2.data import build_dataset

    if not labels or root is None:
        raise InputError("a 'pseudo' dataset needs 'root' (the image pairs) and 'labels' (pseudo-label folder)")
    pair_set = build_dataset(str(pairs), root, **reader_options)
    if teacher is not None:
        label_if_missing(pair_set, labels, str(teacher), label_policy)
    elif label_policy:
        from las2.train.pseudo_label import check_label_policy

        check_label_policy(Path(labels), dict(label_policy))
    return PseudoLabelDataset(pair_set, labels, cache=bool(cache))


def build_train_set(cfg: TrainConfig) -> MixedDataset:
    """All ``data.train`` specs, mixed with their ``repeat`` factors."""
    datasets = [build_dataset_from_spec(s) for s in cfg.data.train]
    for spec, ds in zip(cfg.data.train, datasets, strict=True):
        if len(ds) == 0:
            raise DatasetError(f"training dataset {spec.get('name')!r} at {spec.get('root')} is empty")
    return MixedDataset(datasets, [int(s.get("repeat", 1)) for s in cfg.data.train])


def _photometric_config(options: dict[str, Any]) -> Any:
    from las2.data.augmentation import PhotometricConfig

    try:
        return PhotometricConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in options.items()})
    except TypeError as exc:
        raise InputError(f"bad photometric options {options}: {exc}") from None


class StageTransform:
    """Per-sample transform of a stage: optional random rescaling (``data.augment.scale: [min, max]`` with
    ``data.augment.stretch``, the log2 range of an extra horizontal factor; the result is kept at least as large as
    the crop) and vertical flip (``data.augment.vflip``: its probability); random crop to ``data.crop``; optional
    photometric augmentation of both views (``data.augment.photometric``); for stage 2 the student views
    ``left_student``/``right_student`` are a photometric perturbation of the (clean) crop (``data.perturb``,
    :class:`las2.data.augmentation.PhotometricConfig` fields; ``data.perturb: {enabled: false}`` gives the student the
    clean views)."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.crop = (int(cfg.data.crop[0]), int(cfg.data.crop[1]))
        aug = dict(cfg.data.augment)
        photo = aug.pop("photometric", None)
        scale = aug.pop("scale", None)
        self.stretch = float(aug.pop("stretch", 0.0))
        self.vflip = float(aug.pop("vflip", 0.0))
        if aug:
            raise InputError(f"unknown data.augment option(s) {sorted(aug)}; known: photometric, scale, stretch, vflip")
        if scale is not None and (not isinstance(scale, list | tuple) or len(scale) != 2):
            raise InputError(f"data.augment.scale must be [min, max], got {scale!r}")
        self.scale = (float(scale[0]), float(scale[1])) if scale is not None else None
        if self.scale is not None and not 0 < self.scale[0] <= self.scale[1]:
            raise InputError(f"data.augment.scale must satisfy 0 < min <= max, got {list(self.scale)}")
        if not 0.0 <= self.vflip <= 1.0:
            raise InputError(f"data.augment.vflip is a probability, got {self.vflip}")
        self.augment = _photometric_config(photo) if photo else None
        perturb = dict(cfg.data.perturb)
        enabled = bool(perturb.pop("enabled", True))
        self.perturb = _photometric_config(perturb) if cfg.stage == 2 and enabled else None

    def __call__(self, sample: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        from las2.data.augmentation import photometric, random_crop, random_scale_crop, random_vflip

        if self.scale is not None:  # rescale, flip and crop in one pass over the crop window only
            sample = random_scale_crop(sample, rng, self.crop, self.scale, self.stretch, self.vflip)
        else:
            if self.vflip > 0:
                sample = random_vflip(sample, rng, self.vflip)
            sample = random_crop(sample, self.crop, rng)
        if self.augment is not None:
            sample = photometric(sample, rng, self.augment)
        if self.perturb is not None:
            student = photometric(sample, rng, self.perturb)
            sample["left_student"], sample["right_student"] = student["left"], student["right"]
        return sample


def stage_transform(cfg: TrainConfig) -> StageTransform:
    return StageTransform(cfg)


def protocol_for(spec: dict[str, Any], max_disp: float) -> Any:
    """The evaluation protocol of a validation spec (its ``protocol`` key, else a generic EPE/bad-X one)."""
    from las2.eval.protocol import IMAGE_MEAN, Protocol, get_protocol

    if spec.get("protocol"):
        return get_protocol(str(spec["protocol"]), max_disp)
    metrics = ("epe", "bad1.0", "bad3.0")
    return Protocol(
        str(spec.get("label") or spec["name"]),
        str(spec["name"]),
        metrics,
        dict.fromkeys(metrics, IMAGE_MEAN),
        max_disp=float(max_disp),
    )


def build_loader(
    cfg: TrainConfig, rank: int = 0, world: int = 1, *, train_set: Any = None, pin_memory: bool = False
) -> BatchStream:
    """The training batches of ``cfg`` for process ``rank`` of ``world``: the ``data.train`` specs mixed
    (:func:`build_train_set`, unless ``train_set`` is given), each sample keyed and transformed by the stage
    (:class:`StageTransform`), in a resumable rank-sharded :class:`las2.train.batches.BatchStream` of
    ``cfg.per_device(world)`` samples with ``data.num_workers`` loader processes. The trainer and
    ``benchmarks/train_step.py`` both read their batches from it."""
    keyed = KeyedDataset(train_set if train_set is not None else build_train_set(cfg), stage_transform(cfg), cfg.seed)
    return BatchStream(
        keyed,
        cfg.per_device(world),
        rank,
        world,
        cfg.seed,
        num_workers=cfg.data.num_workers,
        pin_memory=pin_memory,
    )
