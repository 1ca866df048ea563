"""Training configuration: YAML presets with ``base:`` inheritance and ``key=value`` overrides.

The presets ship inside the package (``las2/configs/``) and are named ``las2:NAME`` (e.g. ``las2:stage1-m``,
``las2:cpu-smoke``; :func:`list_presets`), so ``las2 train las2:stage1-s`` works from a pip install; any other
value is a path to your own YAML file.

A preset is a YAML mapping whose keys mirror :class:`TrainConfig`. ``base: other.yaml`` (or a list of files;
paths relative to the preset, or packaged presets such as ``base: las2:stage1-m``) is loaded first and
deep-merged underneath (mappings merge, everything else is replaced). Overrides use dotted keys with YAML
values, e.g. ``optim.lr=1e-4``, ``batch.per_device=4``, ``data.train.0.root=/data/sceneflow`` (integers index
lists; the index one past the end appends, e.g. ``data.train.1.name=synthetic``). Unknown keys raise
:class:`InputError`, so a typo never silently trains with defaults.

The total batch is ``batch.total = batch.per_device × world_size × accumulation``; the trainer derives the
accumulation and refuses a total that does not divide. Without ``batch.per_device`` each process takes
``batch.total / world_size`` samples a step (no accumulation), so a preset runs unchanged on any process count
that divides its total.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from las2.errors import InputError

STAGES = (1, 2, 3)
AMP_MODES = ("none", "bf16", "fp16")
TEACHER_MODES = ("fixed", "ema", "copy")
LOSS_TYPES = ("auto", "final", "sequence")


@dataclass
class ModelSection:
    """Which network to train and how to initialise it.

    ``name``: a registry name (``las2-s`` … ``las2-h``) or ``tiny`` (:class:`las2.train.tiny_model.TinyStereoNet`).
    ``factory``: ``"package.module:callable"`` building any model that follows :mod:`las2.train.interface`
    (overrides ``name``); ``kwargs`` go to the builder. ``weights``: initial weights (``.safetensors``/``.pth``
    or a ``las2 train`` checkpoint). ``init_from``: LAS2-H only, LAS2-M weights for the shared base.
    ``freeze``: module-name prefixes kept frozen (no gradient, BatchNorm statistics fixed) for the first
    ``freeze_steps`` steps. ``sync_bn``: convert BatchNorm to SyncBatchNorm under multi-GPU training.
    ``channels_last``: keep weights and input images in channels-last memory order (same loss; faster
    convolutions with oneDNN on CPUs, notably under bf16 autocast).
    """

    name: str = "las2-s"
    factory: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    weights: str | None = None
    init_from: str | None = None
    backbone_weights: str | None = None
    freeze: list[str] = field(default_factory=list)
    freeze_steps: int = 0
    sync_bn: bool = False
    channels_last: bool = False


@dataclass
class DataSection:
    """Training data. ``train``: list of dataset specs ``{name, root, repeat, …options}``.

    ``name: synthetic`` uses the procedural generator (options ``num_samples``, ``height``, ``width``, ``seed``);
    ``name: pseudo`` reads pairs plus ``las2 pseudo-label`` output (options ``labels``); any other name goes to
    :func:`las2.data.build_dataset`. ``crop``: training crop H, W (multiples of 32). ``max_disp``: pixels with
    gt ≥ max_disp do not supervise. ``augment``: options of the stage-1 augmentation;
    ``perturb``: options of the stage-2 student perturbation.
    """

    train: list[dict[str, Any]] = field(default_factory=list)
    crop: list[int] = field(default_factory=lambda: [384, 768])
    max_disp: float = 192.0
    num_workers: int = 4
    augment: dict[str, Any] = field(default_factory=dict)
    perturb: dict[str, Any] = field(default_factory=dict)


@dataclass
class BatchSection:
    """``total`` samples per optimiser step = ``per_device`` × processes × accumulation.

    ``per_device`` None (not given): ``total / processes``, without accumulation (:meth:`TrainConfig.per_device`).
    """

    total: int = 128
    per_device: int | None = None


@dataclass
class OptimSection:
    """AdamW with a one-cycle schedule (warm-up for ``pct_start`` of the steps to ``lr``, then anneal)."""

    lr: float = 2e-4
    weight_decay: float = 1e-5
    betas: list[float] = field(default_factory=lambda: [0.9, 0.999])
    eps: float = 1e-8
    pct_start: float = 0.01
    div_factor: float = 25.0
    final_div_factor: float = 1e4
    anneal: str = "linear"
    grad_clip: float = 1.0


@dataclass
class LossSection:
    """See :mod:`las2.train.losses`. ``clamp``: stage-3 τ (px). ``feature_levels``: stage-2 levels (None = all).

    ``smoothness`` and ``photometric`` weight the losses of :mod:`las2.train.unlabeled_losses` on the
    pseudo-labelled (real) samples of a batch; 0 turns a term off. ``smoothness_edge_scale`` is its α,
    ``photometric_ssim`` the SSIM share of the photometric error. The photometric term skips samples whose two
    views were recoloured differently (asymmetric photometric augmentation).
    """

    type: str = "auto"
    aux_weight: float = 0.0
    gamma: float = 0.9
    clamp: float | None = None
    disparity_weight: float = 1.0
    feature_weight: float = 1.0
    feature_levels: list[int] | None = None
    smoothness: float = 0.0
    smoothness_edge_scale: float = 10.0
    photometric: float = 0.0
    photometric_ssim: float = 0.85


@dataclass
class TeacherSection:
    """Stage-2 teacher: ``fixed`` (frozen copy of the stage-1 weights, default), ``ema`` (exponential moving
    average of the student, ``ema_decay``) or ``copy`` (hard copy of the student every ``copy_every`` steps).
    ``weights``: teacher weights (default: the student's initial weights)."""

    mode: str = "fixed"
    weights: str | None = None
    ema_decay: float = 0.999
    copy_every: int = 1000


@dataclass
class EmaSection:
    """Weight average of the student (:class:`las2.train.ema.ModelEma`): after every optimiser step
    ``θ_EMA ← decay·θ_EMA + (1 − decay)·θ``. 0 (the default) keeps none. When kept, checkpoints store it
    (``ema``) and ``ema.safetensors`` holds its weights beside ``last.safetensors``."""

    decay: float = 0.0


@dataclass
class ValSection:
    """Periodic validation every ``every`` steps (0 = never) on ``datasets`` (specs as in ``data.train``)."""

    every: int = 0
    datasets: list[dict[str, Any]] = field(default_factory=list)
    max_samples: int = 0


@dataclass
class LogSection:
    """``every``: scalar logging period (steps); ``image_every``: TensorBoard disparity images."""

    every: int = 10
    image_every: int = 500
    tensorboard: bool = True
    progress: bool = True


@dataclass
class CheckpointSection:
    """``every``: checkpoint period (steps); ``keep``: periodic checkpoints kept besides ``last.pt``."""

    every: int = 1000
    keep: int = 3


@dataclass
class TrainConfig:
    """A full training run. ``steps`` is the schedule length; ``--max-steps`` may stop earlier.

    ``amp``: ``none``, ``bf16`` or ``fp16`` (fp16 needs CUDA; uses a gradient scaler). ``device``: ``auto``,
    ``cpu``, ``cuda``. ``threads``: CPU threads per process for torch (0 = torch's default).
    """

    stage: int = 1
    steps: int = 200_000
    seed: int = 0
    amp: str = "none"
    device: str = "auto"
    threads: int = 0
    model: ModelSection = field(default_factory=ModelSection)
    data: DataSection = field(default_factory=DataSection)
    batch: BatchSection = field(default_factory=BatchSection)
    optim: OptimSection = field(default_factory=OptimSection)
    loss: LossSection = field(default_factory=LossSection)
    teacher: TeacherSection = field(default_factory=TeacherSection)
    ema: EmaSection = field(default_factory=EmaSection)
    val: ValSection = field(default_factory=ValSection)
    log: LogSection = field(default_factory=LogSection)
    checkpoint: CheckpointSection = field(default_factory=CheckpointSection)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self) -> TrainConfig:
        """Check values; raises :class:`InputError` naming the bad key."""
        if self.stage not in STAGES:
            raise InputError(f"stage must be 1, 2 or 3 (got {self.stage})")
        if self.steps <= 0:
            raise InputError(f"steps must be positive (got {self.steps})")
        if self.amp not in AMP_MODES:
            raise InputError(f"amp must be one of {AMP_MODES} (got {self.amp!r})")
        if self.teacher.mode not in TEACHER_MODES:
            raise InputError(f"teacher.mode must be one of {TEACHER_MODES} (got {self.teacher.mode!r})")
        if not 0.0 <= float(self.ema.decay) < 1.0:
            raise InputError(f"ema.decay must be in [0, 1), 0 for no weight average (got {self.ema.decay})")
        if self.loss.type not in LOSS_TYPES:
            raise InputError(f"loss.type must be one of {LOSS_TYPES} (got {self.loss.type!r})")
        if len(self.data.crop) != 2 or any(int(c) <= 0 or int(c) % 32 for c in self.data.crop):
            raise InputError(f"data.crop must be [H, W] with multiples of 32 (got {self.data.crop})")
        if self.batch.total <= 0 or (self.batch.per_device is not None and self.batch.per_device <= 0):
            raise InputError("batch.total and batch.per_device must be positive")
        if self.optim.anneal not in ("linear", "cos"):
            raise InputError(f"optim.anneal must be 'linear' or 'cos' (got {self.optim.anneal!r})")
        if not 0.0 <= self.optim.pct_start < 1.0:
            raise InputError(f"optim.pct_start must be in [0, 1) (got {self.optim.pct_start})")
        if not self.data.train:
            raise InputError("data.train lists no dataset")
        for i, spec in enumerate(self.data.train + self.val.datasets):
            if not isinstance(spec, dict) or "name" not in spec:
                raise InputError(f"dataset spec {i} must be a mapping with a 'name' (got {spec!r})")
        return self

    def per_device(self, world_size: int) -> int:
        """Samples per process and micro-step: ``batch.per_device``, or ``batch.total / world_size`` when it is
        not given (:class:`InputError` when the processes do not divide the total)."""
        if self.batch.per_device is not None:
            return int(self.batch.per_device)
        if self.batch.total % world_size:
            raise InputError(
                f"batch.total={self.batch.total} cannot be split over {world_size} process(es); run a number of "
                f"processes that divides it, or set batch.total or batch.per_device"
            )
        return self.batch.total // world_size

    def accumulation(self, world_size: int) -> int:
        """Gradient-accumulation steps so that per_device × world_size × accumulation = total."""
        per_device = self.per_device(world_size)
        per_step = per_device * world_size
        if self.batch.total % per_step:
            raise InputError(
                f"batch.total={self.batch.total} is not a multiple of batch.per_device={per_device}"
                f" × {world_size} process(es); change batch.per_device or batch.total"
            )
        return self.batch.total // per_step


def expand_path(value: Any) -> Any:
    """``~`` and ``$VAR`` / ``${VAR}`` in a path option (other values pass through); an unset variable raises
    :class:`InputError`, so presets can say ``root: ${LAS2_DATA}/SceneFlow``."""
    import os

    if not isinstance(value, str):
        return value
    out = os.path.expanduser(os.path.expandvars(value))
    if "$" in out:
        raise InputError(f"{value!r}: environment variable not set (e.g. export LAS2_DATA=/path/to/datasets)")
    return out


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


PRESET_PREFIX = "las2:"


def preset_dir() -> Path:
    """The folder of the packaged presets (``las2/configs``)."""
    from importlib.resources import files

    return Path(str(files("las2") / "configs"))


def list_presets() -> list[str]:
    """Names of the packaged presets (``las2:NAME``); files starting with ``_`` are bases, not listed."""
    return sorted(p.stem for p in preset_dir().glob("*.yaml") if not p.name.startswith("_"))


def resolve_config(spec: str | Path) -> Path:
    """``las2:NAME`` → the packaged preset file; anything else is a path to a YAML file.

    Raises :class:`InputError` for an unknown preset name (listing the available ones).
    """
    text = str(spec)
    if not text.startswith(PRESET_PREFIX):
        return Path(spec)
    name = text[len(PRESET_PREFIX) :].removesuffix(".yaml")
    path = preset_dir() / f"{name}.yaml"
    if not name or "/" in name or "\\" in name or not path.is_file():
        raise InputError(f"unknown preset {text!r}; available: {', '.join(list_presets())}")
    return path


def config_name(spec: str | Path) -> str:
    """A short name for a config: the preset name of ``las2:NAME``, else the file's stem."""
    text = str(spec)
    if text.startswith(PRESET_PREFIX):
        return text[len(PRESET_PREFIX) :].removesuffix(".yaml")
    return Path(spec).stem


def load_yaml_tree(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a preset (``las2:NAME`` or a path) and its ``base:`` chain into one merged mapping."""
    import yaml

    path = resolve_config(path).resolve()
    if not path.is_file():
        raise InputError(f"config file not found: {path}")
    if path in _seen:
        raise InputError(f"config inheritance loops through {path}")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"cannot parse {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise InputError(f"{path} must hold a YAML mapping")
    bases = raw.pop("base", None) or []
    merged: dict[str, Any] = {}
    for base in [bases] if isinstance(bases, str) else bases:
        base_path = base if str(base).startswith(PRESET_PREFIX) else path.parent / base
        merged = _deep_merge(merged, load_yaml_tree(base_path, (*_seen, path)))
    return _deep_merge(merged, raw)


def apply_overrides(tree: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``a.b.c=value`` strings (values parsed as YAML) to a nested mapping; returns a new mapping."""
    import yaml

    tree = copy.deepcopy(tree)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise InputError(f"override {item!r} must look like key=value (e.g. optim.lr=1e-4)")
        try:
            value = yaml.safe_load(text) if text else None
        except yaml.YAMLError:
            value = text
        parts = key.split(".")
        node: Any = tree
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, list):
                if part.isdigit() and int(part) == len(node):  # one past the end appends an entry
                    node.append([] if nxt.isdigit() else {})
                node = node[_index(node, part, key)]
            else:
                if part not in node or node[part] is None:
                    node[part] = [] if nxt.isdigit() else {}
                node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            idx = int(last) if last.isdigit() else -1
            if idx == len(node):
                node.append(value)
            else:
                node[_index(node, last, key)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise InputError(f"override {item!r}: {'.'.join(parts[:-1])} is not a mapping")
    return tree


def _index(node: list, part: str, key: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise InputError(f"override {key!r}: {part!r} is not a valid index of a list of {len(node)}")
    return int(part)


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise InputError(f"{where or 'config'} must be a mapping (got {data!r})")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise InputError(
            f"unknown config key(s) {', '.join(where + k for k in unknown)}; valid: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        default = fields[name].default_factory() if fields[name].default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value or {}, f"{where}{name}.")
        else:
            kwargs[name] = value
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Build and validate a :class:`TrainConfig` from a (merged) mapping."""
    cfg = _build(TrainConfig, data, "")
    _coerce(cfg)
    return cfg.validate()


def _coerce(cfg: TrainConfig) -> None:
    """Turn YAML scalars into the declared numeric types (``lr: 2e-4`` parses as a string in YAML 1.1)."""
    for section in (cfg, cfg.model, cfg.data, cfg.batch, cfg.optim, cfg.loss, cfg.teacher, cfg.ema, cfg.val, cfg.log):
        for f in dataclasses.fields(section):
            value = getattr(section, f.name)
            kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
            try:
                if kind in ("float", "float | None") and value is not None:
                    setattr(section, f.name, float(value))
                elif kind in ("int", "int | None") and value is not None and not isinstance(value, bool):
                    setattr(section, f.name, int(value))
            except (TypeError, ValueError):
                raise InputError(f"config key {f.name} must be a number (got {value!r})") from None
    for section in (cfg.checkpoint,):
        section.every, section.keep = int(section.every), int(section.keep)


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> TrainConfig:
    """Load a preset (``las2:NAME``, a YAML path, or the defaults when ``path`` is None) and apply ``key=value``
    overrides."""
    tree = load_yaml_tree(path) if path is not None else {}
    tree = apply_overrides(tree, list(overrides or []))
    return config_from_dict(tree)


def dump_config(cfg: TrainConfig) -> str:
    """The fully resolved configuration as YAML text (stored next to checkpoints)."""
    import yaml

    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)
