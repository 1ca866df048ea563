"""Part slots filled by name: one table of the implementations of each interchangeable part of a network.

A slot maps implementation names to factories: ``"correlation"`` (:mod:`las2.models.cost_volume`),
``"regression"`` and ``"upsample"`` (:mod:`las2.models.upsampling`; LAS2-S/M/L and LAS2-H share them),
``"fasternet_block"`` (:mod:`las2.models.layers`), ``"strip_attention"`` (:mod:`las2.models.aggregation`),
``"h_lookup_encoding"`` and ``"h_update_block"`` (:mod:`las2.models.las2_h`). The reference implementations
and the export forms register in ``models/``; the CPU-inference forms register from :mod:`las2.deploy` when it
is imported, so ``models/`` imports nothing of ``deploy/``. A network picks each part by name
(:func:`build_part`) from the options it is given, as one forward serves every variant.

>>> build_part("h_update_block", "merged_gates", update_block)   # a module built from the reference block
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

_SLOTS: dict[str, dict[str, Callable[..., Any]]] = {}


def register_part(slot: str, name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register ``factory`` as implementation ``name`` of ``slot`` (a second registration of the
    same name is refused unless it is the same factory)."""

    def decorate(factory: Callable[..., Any]) -> Callable[..., Any]:
        known = _SLOTS.setdefault(slot, {})
        if name in known and known[name] is not factory:
            raise ValueError(f"part {slot}:{name} is registered twice")
        known[name] = factory
        return factory

    return decorate


def part_names(slot: str) -> tuple[str, ...]:
    """The implementation names registered for ``slot``, in registration order."""
    return tuple(_SLOTS.get(slot, {}))


def build_part(slot: str, name: str, *args: Any, **kwargs: Any) -> Any:
    """Build implementation ``name`` of ``slot`` with the factory's arguments (for a function part, the
    function itself is returned when its factory takes no arguments)."""
    try:
        factory = _SLOTS[slot][name]
    except KeyError:
        known = ", ".join(part_names(slot)) or "none"
        hint = " (the CPU-inference parts register when las2.deploy.inference is imported)"
        raise KeyError(f"no part {name!r} for slot {slot!r}; registered: {known}{hint}") from None
    return factory(*args, **kwargs)
