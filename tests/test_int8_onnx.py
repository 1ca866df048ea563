"""benchmarks/int8_onnx.py: which nodes each scope quantises, the calibration pairs, and one quantised graph."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

NODES = [
    ("/fnet/backbone/stages_0/Conv", "Conv"),
    ("/fnet/fpn/ConvTranspose", "ConvTranspose"),
    ("/cost_agg/conv1/Conv", "Conv"),
    ("/correlation/MatMul", "MatMul"),
    ("/refine_1/Conv", "Conv"),
    ("/fnet/Add", "Add"),
]


def test_scopes_leave_the_right_nodes_in_float32(benchmark_script):
    q8 = benchmark_script("int8_onnx")
    assert q8.excluded_nodes(NODES, "all") == []
    assert q8.excluded_nodes(NODES, "encoder_aggregation") == ["/correlation/MatMul", "/refine_1/Conv"]
    assert q8.excluded_nodes(NODES, "encoder") == ["/cost_agg/conv1/Conv", "/correlation/MatMul", "/refine_1/Conv"]


def _write_pairs(root: Path, names: list[str], size: tuple[int, int] = (40, 72)) -> None:
    from las2.data import formats

    rng = np.random.default_rng(0)
    for name in names:
        (root / name).mkdir(parents=True)
        for view in ("im0.png", "im1.png"):
            formats.write_image(root / name / view, rng.integers(0, 256, (*size, 3), dtype=np.uint8))


def test_calibration_pairs_spread_over_the_folders(tmp_path: Path, benchmark_script):
    q8 = benchmark_script("int8_onnx")
    _write_pairs(tmp_path, [f"pair{i}" for i in range(5)])
    (tmp_path / "no_pair").mkdir()  # a folder without im0/im1 is not a pair
    assert [p.name for p in q8.calibration_pairs(tmp_path, 3)] == ["pair0", "pair2", "pair4"]
    with pytest.raises(SystemExit, match="5 pair folders"):
        q8.calibration_pairs(tmp_path, 6)


def test_quantise_puts_int8_only_where_the_scope_says(tmp_path: Path, benchmark_script):
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime.quantization")
    from onnx import TensorProto, helper, numpy_helper

    q8 = benchmark_script("int8_onnx")
    rng = np.random.default_rng(1)
    weights = [numpy_helper.from_array(rng.standard_normal((4, 3, 3, 3)).astype(np.float32), f"w{i}") for i in (0, 1)]
    nodes = [
        helper.make_node("Conv", ["left", "w0"], ["f"], name="/fnet/Conv", pads=[1, 1, 1, 1]),
        helper.make_node("Conv", ["right", "w1"], ["g"], name="/refine_1/Conv", pads=[1, 1, 1, 1]),
        helper.make_node("Add", ["f", "g"], ["disparity"], name="/Add"),
    ]
    shape = [1, 3, 32, 64]
    graph = helper.make_graph(
        nodes,
        "pair",
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, shape) for n in ("left", "right")],
        [helper.make_tensor_value_info("disparity", TensorProto.FLOAT, [1, 4, 32, 64])],
        initializer=weights,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    fp32 = tmp_path / "fp32.onnx"
    onnx.save(model, str(fp32))
    _write_pairs(tmp_path / "calib", ["a", "b"])
    calib = q8.calibration_inputs(q8.calibration_pairs(tmp_path / "calib", 2), (32, 64))

    out = q8.quantise(fp32, tmp_path / "int8.onnx", "encoder", calib)
    quantised = onnx.load(str(out))
    dequantised = {n.output[0] for n in quantised.graph.node if n.op_type == "DequantizeLinear"}
    conv_inputs = {n.name: set(n.input) for n in quantised.graph.node if n.op_type == "Conv"}
    assert conv_inputs["/fnet/Conv"] <= dequantised  # its input and weight come through QDQ
    assert not conv_inputs["/refine_1/Conv"] & dequantised  # left in float32
    assert not (tmp_path / "int8.pre.onnx").exists()
