"""``las2 export``: the default export (dynamo, opset 18) of a fixed-size graph, checked by the command."""

from __future__ import annotations

import argparse

import pytest

pytest.importorskip("onnx")
pytest.importorskip("onnxscript")
pytest.importorskip("onnxruntime")

from las2.commands import export  # noqa: E402
from las2.errors import InputError, Las2Error  # noqa: E402

pytestmark = pytest.mark.slow  # ONNX export


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_export_command_writes_a_checked_graph(tmp_path, capsys, shared_dir):
    import onnx

    weights = shared_dir / "reference" / "las2" / "las2_s_random.safetensors"
    if not weights.is_file():
        pytest.skip(f"{weights} not found")
    out = tmp_path / "s.onnx"
    args = parse("--model", "las2-s", "--weights", str(weights), "--height", "64", "--width", "256", "-o", str(out))
    assert export.run(args) == 0
    err = capsys.readouterr().err
    assert "check 64x256" in err and "-> ok" in err
    graph = onnx.load(str(out))
    assert [o.version for o in graph.opset_import if o.domain in ("", "ai.onnx")] == [18]
    assert [i.name for i in graph.graph.input] == ["left", "right"]
    assert [o.name for o in graph.graph.output] == ["disparity", "confidence"]
    assert not any(n.op_type == "BatchNormalization" for n in graph.graph.node)  # folded before export


def test_export_command_fails_without_writing_when_check_fails(tmp_path):
    out = tmp_path / "s.onnx"
    args = parse(
        "--model",
        "las2-s",
        "--weights",
        "random",
        "--height",
        "64",
        "--width",
        "192",
        "-o",
        str(out),
        "--opset",
        "17",
        "--tolerance",
        "1e-12",  # onnxruntime and PyTorch fp32 differ by more somewhere (a negative tolerance is refused)
    )
    with pytest.raises(Las2Error, match="was not written"):
        export.run(args)
    assert not out.exists()


@pytest.mark.parametrize(
    "argv,match",
    [
        (("--model", "las2-s", "--iters", "2"), "las2-h only"),
        (("--model", "sgbm"), "supports"),
        (("--model", "las2-s", "--weights", "random"), ".onnx"),
    ],
)
def test_export_command_rejects_bad_options(tmp_path, argv, match):
    out = tmp_path / ("model.txt" if match == ".onnx" else "m.onnx")
    with pytest.raises(InputError, match=match):
        export.run(parse(*argv, "-o", str(out)))
