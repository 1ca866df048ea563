"""Which model a (model, weights) request means: the variant is read from the checkpoint unless it is named.

Used by :class:`las2.StereoMatcher` and so by every CLI command: ``--weights LAS2_M.pth`` alone builds LAS2-M;
``--model las2-s --weights LAS2_M.pth`` is refused in one sentence naming both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from las2.errors import CheckpointError, InputError
from las2.weights_spec import weights_spec


@dataclass
class ModelChoice:
    """The outcome of :func:`choose_model`.

    Attributes:
        name: registry name (``las2-s`` … ``las2-h``).
        weights: what to pass to :func:`las2.create_model` (None, a shipped file or a state dict already read).
        description: the weights in words, for ``repr`` and the CLI's first line.
    """

    name: str
    weights: Any
    description: str


def choose_model(model: str | None, weights: str | Path | None) -> ModelChoice:
    """Resolve a model name (or None) and a weights argument to one variant and its weights.

    Args:
        model: a registry name, or None to take the variant from the checkpoint (or, without a checkpoint, the
            model whose trained weights ship with las2, see :func:`las2.models.pretrained.default_model`).
        weights: ``"default"`` (the shipped weights of that model, random with a warning when none ship);
            None, ``"random"`` or ``"none"`` (random initialisation, :func:`las2.weights_spec.weights_spec`);
            a checkpoint path or an ``hf:`` spec (downloaded once; for ``hf:official/<variant>`` the variant is
            known, and checked, before downloading).
    Raises:
        CheckpointError: ``model`` names another variant than the checkpoint holds, or the checkpoint is not a
            LAS2 variant and no model was named.
    """
    from las2.models.pretrained import default_model
    from las2.models.registry import canonical_name, list_models

    weights = weights_spec(weights)
    tag = None
    if model is not None:
        from las2.models.records import split_tag

        model, tag = split_tag(model)
    name = canonical_name(model) if model is not None else None
    if name is not None and name not in list_models():
        raise InputError(f"unknown model {model!r}; choose one of: {', '.join(list_models())}")
    if tag is not None:
        from las2.models.records import get_record, tag_weights

        if weights is None or str(weights) != "default":
            raise InputError(f"{name}.{tag} names its weights; drop the weights argument (--weights)")
        weights = tag_weights(get_record(name), tag)
    if weights is None or str(weights) == "default":
        return _shipped_or_random(name or default_model(), weights)
    from las2.models.hub import official_variant, resolve_weights
    from las2.models.weights import describe_state_dict, read_state_dict, variant_of

    spec = str(weights)
    announced = official_variant(spec)
    if name is not None and announced is not None and announced != name:
        raise CheckpointError(f"{spec} holds {announced} weights, but the model asked for is {name}; {_HINT}")
    path = resolve_weights(spec)
    state = read_state_dict(path)
    found = variant_of(state)
    if name is None:
        if found is None:
            raise CheckpointError(
                f"cannot tell which LAS2 variant {path.name} is ({describe_state_dict(state)[0]}); name the model"
            )
        name = found
    elif found is not None and found != name:
        raise CheckpointError(
            f"{path.name} is {describe_state_dict(state)[0]}, but the model asked for is {name}; {_HINT}"
        )
    how = "" if model is not None else ", variant read from the checkpoint"
    return ModelChoice(name, state, f"{spec} ({name}{how})")


_HINT = "leave the model out to use the checkpoint's variant"


def _shipped_or_random(name: str, weights: str | None) -> ModelChoice:
    import warnings

    if weights is None:
        return ModelChoice(name, None, "random initialisation (no weights loaded)")
    from las2.models.pretrained import default_weights

    shipped = default_weights(name)
    if shipped is None:
        warnings.warn(
            f"no trained weights ship with las2 for {name}; using random initialisation "
            "(give a checkpoint for meaningful disparities: --weights FILE, in Python weights=FILE)",
            stacklevel=4,
        )
        return ModelChoice(name, None, "random initialisation (no trained weights ship for this model)")
    return ModelChoice(name, shipped, f"shipped default weights {shipped.name}")
