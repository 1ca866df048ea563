"""One record per model: its facts agree with the model it builds, and registration has no import circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import las2
from las2.errors import InputError
from las2.models.hub import official_files, official_variant
from las2.models.pretrained import SHIPPED
from las2.models.records import all_records, checkpoint_identity, get_record, is_iterative, record_of
from las2.models.weights import describe_state_dict, variant_of

PACKAGE = Path(las2.__file__).resolve().parent


@pytest.mark.parametrize("record", all_records(), ids=lambda r: r.name)
def test_record_describes_the_model_it_builds(record):
    model = las2.create_model(record.name)
    state = model.state_dict()
    assert isinstance(model, record.model_class) and record_of(model) is record
    assert checkpoint_identity(state) == (record.agg_blocks, record.iterative)
    assert variant_of(state) == record.name
    assert describe_state_dict(state)[0].startswith(record.label)
    assert is_iterative(model) is record.iterative
    assert model.config is record.config


def test_files_come_from_the_records():
    assert official_files() == {r.name: r.official_file for r in all_records() if r.official_file}
    assert official_files()["las2-m"] == "LAS2_M.pth"
    assert official_variant("hf:official/las2-h") == "las2-h"
    assert SHIPPED == {"las2-s": "las2_s.safetensors"}
    assert get_record("LAS2_M") is get_record("las2m") is get_record("las2-m")


def test_is_iterative_for_wrappers_and_other_architectures():
    from las2.deploy.inference import optimize_for_inference
    from las2.train.tiny_model import TinyStereoNet

    assert is_iterative(optimize_for_inference(las2.create_model("las2-s"))) is False
    assert is_iterative(optimize_for_inference(las2.create_model("las2-h", iters=1))) is True
    assert is_iterative(TinyStereoNet()) is False
    assert is_iterative(object(), default=None) is None


def test_h_from_m_through_the_record():
    m = las2.create_model("las2-m")
    h = las2.create_model("las2-h", init_from=m.state_dict())
    assert h.init_report is not None and h.init_report.copied
    with pytest.raises(InputError, match="init_from"):
        las2.create_model("las2-s", init_from=m.state_dict())


def _import_edges() -> dict[str, set[str]]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    edges: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
            edges[name] |= {t for t in targets if t in modules and t != name}
    return edges


def _reaches(edges: dict[str, set[str]], start: str, goal: str) -> bool:
    seen, todo = set(), [start]
    while todo:
        node = todo.pop()
        for nxt in edges[node]:
            if nxt == goal:
                return True
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return False


def test_no_import_circle_among_models_and_no_low_module_imports_up():
    edges = _import_edges()
    layers = ("models", "deploy", "data", "eval")
    low_modules = ("las2.inference.padding", "las2.inference.prediction")
    low = [m for m in edges if (m.count(".") and m.split(".")[1] in layers) or m in low_modules]
    circles = sorted(m for m in low if _reaches(edges, m, m))
    assert circles == []
    up = sorted(
        (m, t)
        for m in low
        for t in edges[m]
        if t in ("las2.inference.api", "las2.cli", "las2.inference.matchers") or ".commands" in t
    )
    assert up == []
