"""Initialising LAS2-H from LAS2-M weights, and freezing / unfreezing that shared base during training.

LAS2-H shares M's feature network (``fnet``) and aggregation (``cost_agg``, same depths) key for key; its image stem
``stem_2`` has the same conv shapes as M's (M follows them with BatchNorm, H with InstanceNorm). The paper trains H
from M and keeps the base frozen for the first 100K steps of stage 1.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from torch import Tensor, nn

from las2.errors import CheckpointError

BASE_MODULES: tuple[str, ...] = ("fnet", "cost_agg")
"""Top-level modules of LAS2-H that LAS2-M provides and :func:`freeze_base` freezes by default."""

logger = logging.getLogger(__name__)


@dataclass
class InitReport:
    """What :func:`init_from_m` did.

    Attributes:
        source: the checkpoint it read (path or ``"state dict"``).
        copied: H state-dict keys filled from the checkpoint (name and shape match).
        left_random: H keys left at their random initialisation (absent from the checkpoint, mis-shaped, or
            outside the requested modules).
        unused: checkpoint keys with no counterpart in H (M's upsampling head, its stem BatchNorm, …).
    """

    source: str
    copied: list[str] = field(default_factory=list)
    left_random: list[str] = field(default_factory=list)
    unused: list[str] = field(default_factory=list)

    def by_module(self) -> dict[str, tuple[int, int]]:
        """``{top-level module: (keys copied, keys in H)}`` over every H module."""
        copied = Counter(k.split(".", 1)[0] for k in self.copied)
        total = Counter(k.split(".", 1)[0] for k in self.copied + self.left_random)
        return {name: (copied[name], total[name]) for name in total}

    def summary(self) -> str:
        """A few lines for a log: per-module counts, then the checkpoint keys that were not used."""
        lines = [f"init from {self.source}: copied {len(self.copied)} of {len(self.copied) + len(self.left_random)}"]
        for name, (done, total) in self.by_module().items():
            state = "copied" if done == total else ("random" if done == 0 else "partly copied")
            lines.append(f"  {name}: {done}/{total} keys {state}")
        if self.unused:
            prefixes = sorted({k.split(".", 1)[0] for k in self.unused})
            lines.append(f"  unused from checkpoint: {len(self.unused)} keys ({', '.join(prefixes)})")
        return "\n".join(lines)


def _load(weights: str | Path | dict[str, Tensor]) -> tuple[dict[str, Tensor], str]:
    from las2.models.weights import normalize_state_dict, read_state_dict

    if isinstance(weights, dict):
        return normalize_state_dict(weights), "state dict"
    from las2.models.hub import resolve_weights

    path = resolve_weights(weights)
    return read_state_dict(path), str(path)


def init_from_m(
    model: nn.Module,
    weights: str | Path | dict[str, Tensor],
    modules: tuple[str, ...] | None = None,
) -> InitReport:
    """Copy every LAS2-M tensor whose name and shape match into ``model`` (a LAS2-H); leave the rest random.

    Args:
        model: the target model (normally a fresh :class:`las2.models.las2_h.LAS2H`).
        weights: LAS2-M checkpoint: path, ``"hf:…"`` spec or state dict.
        modules: restrict copying to these top-level modules (e.g. ``BASE_MODULES``); None copies all that match.
    Returns:
        An :class:`InitReport` (also logged at INFO level on ``las2.models.shared_base``).
    Raises:
        CheckpointError: the checkpoint is not a LAS2-M state dict (another variant, or not LAS2 at all).
    """
    from las2.models.records import get_record, record_for_state
    from las2.models.weights import describe_state_dict

    state, source = _load(weights)
    described, _ = describe_state_dict(state)
    if record_for_state(state) is not get_record("las2-m"):
        raise CheckpointError(f"init_from expects LAS2-M weights, but {source} is {described}")
    mine = model.state_dict()
    wanted = set(mine) if modules is None else {k for k in mine if k.split(".", 1)[0] in modules}
    copy = {k: state[k] for k in sorted(wanted & set(state)) if state[k].shape == mine[k].shape}
    converted = {
        k: (v.to(mine[k].dtype) if v.is_floating_point() and mine[k].is_floating_point() else v)
        for k, v in copy.items()
    }
    result = model.load_state_dict(converted, strict=False)
    if result.unexpected_keys:  # cannot happen: keys were taken from the model's own state dict
        raise CheckpointError(f"unexpected keys while copying: {result.unexpected_keys[:5]}")
    report = InitReport(
        source=source,
        copied=[k for k in mine if k in copy],
        left_random=[k for k in mine if k not in copy],
        unused=[k for k in state if k not in mine],
    )
    logger.info(report.summary())
    return report


def _set_trainable(model: nn.Module, modules: tuple[str, ...], trainable: bool) -> list[str]:
    """Set ``requires_grad`` on every parameter of the named top-level modules; returns the parameter names."""
    names = []
    for name in modules:
        child = getattr(model, name, None)
        if not isinstance(child, nn.Module):
            raise ValueError(f"{type(model).__name__} has no module named {name!r}")
        for key, parameter in child.named_parameters():
            parameter.requires_grad_(trainable)
            names.append(f"{name}.{key}")
    return names


def freeze_base(model: nn.Module, modules: tuple[str, ...] = BASE_MODULES, bn_eval: bool = True) -> list[str]:
    """Stop training the shared base: ``requires_grad = False`` on every parameter of ``modules``.

    With ``bn_eval`` (default) their BatchNorm layers also keep their running statistics: the modules are put in
    eval mode now and, for a :class:`~las2.models.las2_h.LAS2H`, again by every later ``model.train()``.
    Returns the names of the frozen parameters. Undo with :func:`unfreeze_base`.
    """
    frozen = _set_trainable(model, modules, False)
    if bn_eval:
        for name in modules:
            getattr(model, name).eval()
    if bn_eval and hasattr(model, "frozen_modules"):
        model.frozen_modules = tuple(dict.fromkeys((*model.frozen_modules, *modules)))
    return frozen


def unfreeze_base(model: nn.Module, modules: tuple[str, ...] = BASE_MODULES) -> list[str]:
    """Make ``modules`` trainable again (``requires_grad = True``) and restore their train/eval mode to the model's.

    Returns the names of the unfrozen parameters.
    """
    thawed = _set_trainable(model, modules, True)
    for name in modules:
        getattr(model, name).train(model.training)
    if hasattr(model, "frozen_modules"):
        model.frozen_modules = tuple(m for m in model.frozen_modules if m not in modules)
    return thawed
