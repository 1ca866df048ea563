"""One record per model: its facts agree with the model it builds, and registration has no import circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch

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
    assert official_files() == {r.name: (r.hub_repo, r.official_file) for r in all_records() if r.official_file}
    assert official_files()["las2-m"] == ("tomtomtommi/LiteAnyStereoV2", "LAS2_M.pth")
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
    """The layers, bottom up: models → deploy → inference → data → rig / eval → outputs, train → commands → serve
    (a front end over ``las2 predict``'s options) → cli. No module imports one of a layer above its own, and the
    lower layers hold no import circle."""
    edges = _import_edges()
    order = ["models", "deploy", "inference", "data", "rig|eval", "outputs|train", "commands", "serve", "cli"]
    rank = {part: i for i, layer in enumerate(order) for part in layer.split("|")}

    def layer(module: str) -> int | None:
        parts = module.split(".")
        return rank.get(parts[1]) if len(parts) > 1 else None

    low = [m for m in edges if (layer(m) or 0) <= rank["inference"] and layer(m) is not None]
    circles = sorted(m for m in low if _reaches(edges, m, m))
    assert circles == []
    up = sorted(
        (m, t) for m in edges for t in edges[m] if layer(m) is not None and layer(t) is not None and layer(t) > layer(m)
    )
    assert up == []


def test_weight_tags_name_the_records_weights():
    import las2.models.pretrained
    from las2.models.records import split_tag, tagged_names
    from las2.models.registry import list_models

    assert split_tag("las2-m.official") == ("las2-m", "official") and split_tag("las2-s") == ("las2-s", None)
    with pytest.raises(InputError, match="unknown weight tag"):
        split_tag("las2-s.best")
    assert "las2-s.shipped" in tagged_names() and "las2-m.official" in tagged_names()
    assert "las2-m.shipped" not in tagged_names()  # no trained LAS2-M ships in the package
    assert set(list_models(tags=True)) == set(list_models()) | set(tagged_names())
    shipped = las2.create_model("las2-s.shipped")
    reference = las2.create_model("las2-s", weights=las2.models.pretrained.default_weights("las2-s"))
    for a, b in zip(shipped.state_dict().values(), reference.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(InputError, match="drop the weights argument"):
        las2.create_model("las2-s.shipped", weights="x.pth")
    with pytest.raises(InputError, match="no trained weights ship"):
        las2.create_model("las2-m.shipped")
    matcher = las2.StereoMatcher("las2-s.shipped", optimize=False)
    assert matcher.model_name == "las2-s" and matcher.weights_description.startswith("shipped")
