"""One record per model: everything las2 knows about a model, next to the model's own code.

Each model module ends with ``register(ModelRecord(...))``; ``las2/models/__init__.py`` imports the built-in
model modules, so every record exists as soon as any ``las2.models`` module is imported (as in timm). This
module imports no model code: model modules import it, never the reverse, so registration has no import
circle. :mod:`las2.models.registry` builds models from the records; :mod:`las2.models.weights`,
:mod:`las2.models.hub` and :mod:`las2.models.pretrained` read checkpoint identity, official file names and
shipped files from them.
"""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

AGG_BLOCK_KEY = re.compile(r"^cost_agg\.(.+)\.block\.spatial_mixing\.partial_conv3\.weight$")
"""State-dict keys of the aggregation's FasterNet blocks: their count identifies a LAS2 checkpoint."""

ITERATIVE_PREFIX = "update_block."
"""State-dict prefix of the iterative GRU tail (present in LAS2-H checkpoints only)."""


@dataclass(frozen=True)
class ModelRecord:
    """The facts of one model.

    Attributes:
        name: registry name (``las2-m``); :func:`canonical_name` spellings (``LAS2_M``, ``las2m``) map to it.
        build: ``build(**kwargs) -> nn.Module`` with random initialisation (kwargs such as ``iters``).
        description: one line for ``list_models`` / the CLI.
        label: display name (``LAS2-M``), used in checkpoint descriptions.
        config: the model's configuration object (e.g. :data:`las2.models.las2.LAS2_M`).
        model_class: the class ``build`` returns (used to find a built model's record).
        aliases: further names accepted by :func:`las2.create_model`.
        hub_repo: the Hugging Face repository holding ``official_file`` (the authors' release), or None.
        official_file: the authors' checkpoint file name in ``hub_repo`` (weight tag ``<name>.official``, or the
            weights spec ``hf:official/<name>``), or None.
        shipped_file: file under ``las2/assets/`` with trained weights shipped in the package (weight tag
            ``<name>.shipped``), or None.
        agg_blocks: number of FasterNet blocks in the checkpoint's aggregation (``cost_agg``): with ``iterative``
            it identifies which model a checkpoint holds.
        iterative: whether the model refines its estimate over ``iters`` iterations (LAS2-H).
        init_from: a model whose checkpoint can initialise this one (``create_model(name, init_from=...)``).
    """

    name: str
    build: Callable[..., Any]
    description: str = ""
    label: str = ""
    config: Any = None
    model_class: type | None = None
    aliases: tuple[str, ...] = ()
    hub_repo: str | None = None
    official_file: str | None = None
    shipped_file: str | None = None
    agg_blocks: int | None = None
    iterative: bool = False
    init_from: str | None = None


_RECORDS: dict[str, ModelRecord] = {}
_ALIASES: dict[str, str] = {}


WEIGHT_TAGS = ("shipped", "official")
"""Weight tags of a model name (``las2-s.shipped``, ``las2-m.official``): the weights a record names."""


def split_tag(name: str) -> tuple[str, str | None]:
    """``"las2-m.official"`` → ``("las2-m", "official")``; a name without a tag → ``(name, None)``. An unknown
    tag is an :class:`~las2.errors.InputError`."""
    base, dot, tag = str(name).strip().rpartition(".")
    if not dot or not base.lower().startswith("las2"):
        return str(name), None
    tag = tag.lower()
    if tag not in WEIGHT_TAGS:
        from las2.errors import InputError

        raise InputError(f"unknown weight tag {tag!r} in {name!r}; tags: {', '.join(WEIGHT_TAGS)}")
    return base, tag


def tagged_names() -> list[str]:
    """Every ``<model>.<tag>`` whose weights a record names: ``.shipped`` where a file ships in the package,
    ``.official`` where the authors released a checkpoint."""
    out = []
    for record in all_records():
        if record.shipped_file:
            out.append(f"{record.name}.shipped")
        if record.official_file and record.hub_repo:
            out.append(f"{record.name}.official")
    return out


def tag_weights(record: ModelRecord, tag: str) -> str:
    """The weights spec ``<record.name>.<tag>`` names: ``"hf:official/<name>"`` (the authors' checkpoint) or
    ``"default"`` (the file shipped in the package); a tag the record has no weights for is an
    :class:`~las2.errors.InputError`."""
    from las2.errors import InputError

    if tag == "official":
        if not (record.official_file and record.hub_repo):
            raise InputError(f"the authors released no checkpoint for {record.name}")
        return f"hf:official/{record.name}"
    if not record.shipped_file:
        known = ", ".join(tagged_names())
        raise InputError(f"no trained weights ship with las2 for {record.name}; tagged names: {known}")
    return "default"


def canonical_name(name: str) -> str:
    """``"LAS2_M"``, ``"las2m"`` and ``"las2-m"`` all mean ``"las2-m"``; registered aliases map to their model."""
    key = name.strip().lower().replace("_", "-")
    if key.startswith("las2") and not key.startswith("las2-") and len(key) > 4:
        key = "las2-" + key[4:]
    return _ALIASES.get(key, key)


def register(record: ModelRecord) -> ModelRecord:
    """Add (or replace) a model record; returns it."""
    key = canonical_name(record.name)
    _RECORDS[key] = record
    for alias in record.aliases:
        _ALIASES[alias.strip().lower().replace("_", "-")] = key
    return record


def get_record(name: str) -> ModelRecord | None:
    """The record of a registered model name (any spelling :func:`canonical_name` accepts), or None."""
    return _RECORDS.get(canonical_name(name))


def all_records() -> list[ModelRecord]:
    """Every registered record, sorted by name."""
    return [_RECORDS[k] for k in sorted(_RECORDS)]


def record_of(model: Any) -> ModelRecord | None:
    """The record that built ``model``: its class is the record's ``model_class`` and, where the record has a
    config, ``model.config`` equals it (S, M and L share one class). None when no record fits."""
    config = getattr(model, "config", None)
    for exact in (True, False):
        for record in _RECORDS.values():
            cls = record.model_class
            if cls is None or not (type(model) is cls if exact else isinstance(model, cls)):
                continue
            if record.config is None or record.config == config:
                return record
    return None


def wrapped_model(model: Any) -> Any | None:
    """The model inside a wrapper (``model`` of the inference copy of :mod:`las2.deploy.inference` or of a
    compiled model, ``module`` of DDP, ``_orig_mod`` of torch.compile), or None."""
    inner = getattr(model, "module", None) or getattr(model, "_orig_mod", None) or getattr(model, "model", None)
    return inner if inner is not model else None


def is_iterative(model: Any, default: bool | None = False) -> bool | None:
    """Whether ``model`` refines over iterations (takes ``iters``): the one answer for API, export and training.

    In order: the model's own ``iterative`` attribute (the training interface); the record of its class; a
    wrapped model (``model`` of the inference copy of :mod:`las2.deploy.inference`, ``module`` of DDP,
    ``_orig_mod`` of torch.compile); an ``iters`` parameter of ``infer``/``forward``. ``default`` when none of
    these says.
    """
    flag = getattr(model, "iterative", None)
    if isinstance(flag, bool):
        return flag
    record = record_of(model)
    if record is not None:
        return record.iterative
    inner = wrapped_model(model)
    if inner is not None:
        return is_iterative(inner, default)
    target = getattr(model, "infer", None) or getattr(model, "forward", None)
    if callable(target):
        try:
            if "iters" in inspect.signature(target).parameters:
                return True
        except (TypeError, ValueError):  # builtins without a signature
            pass
    return default


def checkpoint_identity(state: Mapping[str, Any]) -> tuple[int, bool]:
    """(aggregation FasterNet blocks, has the iterative tail) of a state dict: what identifies a checkpoint."""
    blocks = sum(1 for key in state if AGG_BLOCK_KEY.match(key))
    return blocks, any(key.startswith(ITERATIVE_PREFIX) for key in state)


def record_for_state(state: Mapping[str, Any]) -> ModelRecord | None:
    """The registered model a state dict belongs to (by :func:`checkpoint_identity`), or None."""
    identity = checkpoint_identity(state)
    for record in all_records():
        if record.agg_blocks is not None and (record.agg_blocks, record.iterative) == identity:
            return record
    return None
