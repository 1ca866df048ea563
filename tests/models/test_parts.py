"""Part slots filled by name (las2.models.parts) and LAS2-H's use of them."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from las2.models import parts


def test_register_build_and_refuse_unknown_or_twice():
    @parts.register_part("test_slot", "double")
    def double(x):
        return 2 * x

    assert parts.build_part("test_slot", "double", 4) == 8
    assert "double" in parts.part_names("test_slot")
    parts.register_part("test_slot", "double")(double)  # the same factory again is fine
    with pytest.raises(ValueError, match="registered twice"):
        parts.register_part("test_slot", "double")(lambda x: x)
    with pytest.raises(KeyError, match="no part 'triple' for slot 'test_slot'; registered: double"):
        parts.build_part("test_slot", "triple", 1)


def test_las2_h_slots_hold_every_name_its_part_tables_use():
    import las2.deploy.inference  # noqa: F401  (registers the CPU-inference parts)
    from las2.models.las2_h import H_CPU_INFERENCE_PARTS, H_EXPORT_PARTS

    for table in (H_CPU_INFERENCE_PARTS, H_EXPORT_PARTS):
        for slot, name in table.items():
            assert name in parts.part_names(slot), (slot, name)
            assert "reference" in parts.part_names(slot)


def test_models_import_nothing_from_deploy():
    root = Path(__import__("las2").__file__).parent / "models"
    offenders = []
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            offenders += [f"{path.name}: {n}" for n in names if n.startswith(("las2.deploy", "las2.inference"))]
    assert offenders == []
