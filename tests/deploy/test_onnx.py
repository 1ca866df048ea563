"""ONNX export of LAS2-S at small sizes, checked with onnxruntime; the OnnxMatcher API."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from las2.deploy.onnx import FP16_TOLERANCE, compare_onnx, export_onnx  # noqa: E402
from las2.errors import InputError  # noqa: E402
from las2.inference.onnx import OnnxMatcher
from las2.inference.sample import sample_pair  # noqa: E402

pytestmark = pytest.mark.slow  # ONNX export


@pytest.fixture(scope="module")
def dynamic_graph(model_s, tmp_path_factory):
    """LAS2-S exported with symbolic batch/height/width (TorchScript exporter, opset 17: the quick one)."""
    path = tmp_path_factory.mktemp("onnx") / "s_dynamic.onnx"
    return export_onnx(model_s, path, 64, 256, dynamic=True, opset=17)


@pytest.mark.parametrize("size", [(64, 256), (96, 320)])
def test_dynamic_export_matches_pytorch_at_two_sizes(dynamic_graph, model_s, size):
    left, right = sample_pair(*size)
    check = compare_onnx(dynamic_graph, model_s, left, right)
    assert check.disparity_max_abs <= 1e-3
    assert check.confidence_max_abs <= 1e-4
    assert (check.height, check.width) == size


def test_dynamic_graph_runs_a_batch(dynamic_graph, model_s):
    left, right = sample_pair(64, 192)
    left2, right2 = np.concatenate([left, right]), np.concatenate([right, left])
    disparity, confidence = OnnxMatcher(dynamic_graph).run(left2, right2)
    assert disparity.shape == confidence.shape == (2, 1, 64, 192)
    with torch.inference_mode():
        ref, _ = model_s.infer(torch.from_numpy(left2), torch.from_numpy(right2))
    assert np.abs(disparity - ref.numpy()).max() <= 1e-3


def test_onnx_matcher_predict_matches_stereo_matcher(dynamic_graph, model_s):
    import las2

    left, right = sample_pair(70, 200)  # not multiples of 32: padded and cropped back
    left_hwc, right_hwc = left[0].transpose(1, 2, 0), right[0].transpose(1, 2, 0)
    result = OnnxMatcher(dynamic_graph, threads=1).predict(left_hwc, right_hwc)
    expected = las2.StereoMatcher(model_s).predict(left_hwc, right_hwc)
    assert result.disparity.shape == result.confidence.shape == (70, 200)
    assert result.disparity.dtype == result.confidence.dtype == np.float32
    assert np.abs(result.disparity - expected.disparity).max() <= 1e-3
    assert np.abs(result.confidence - expected.confidence).max() <= 1e-4
    bare = OnnxMatcher(dynamic_graph, threads=1).predict(left_hwc, right_hwc, confidence=False)
    assert bare.confidence is None
    np.testing.assert_array_equal(bare.disparity, result.disparity)


def test_fixed_graph_pads_smaller_inputs_and_rejects_larger(model_s, tmp_path):
    pytest.importorskip("onnxscript")
    path = export_onnx(model_s, tmp_path / "s_fp16.onnx", 64, 256, fp16=True)  # dynamo exporter, opset 18
    matcher = OnnxMatcher(path)
    assert matcher.fixed_size == (64, 256)
    left, right = sample_pair(64, 256)
    check = compare_onnx(path, model_s, left, right)
    assert check.disparity_max_abs <= FP16_TOLERANCE  # fp16 graph vs fp32 PyTorch
    small = matcher.predict(left[0, :, :50, :230].transpose(1, 2, 0), right[0, :, :50, :230].transpose(1, 2, 0))
    assert small.disparity.shape == (50, 230) and np.isfinite(small.disparity).all()
    big = np.zeros((96, 256, 3), dtype=np.uint8)
    with pytest.raises(InputError, match="fixed input of 64×256"):
        matcher.predict(big, big)


def test_fixed_graph_agrees_with_pytorch_on_smaller_pairs_or_refuses_them(model_s, tmp_path):
    """A fixed graph serves every size InputPadder pads to its size, exactly as PyTorch; other sizes are refused
    (padding a 50×200 pair to 64×256 instead of InputPadder's 64×224 changes the disparities)."""
    import las2

    path = export_onnx(model_s, tmp_path / "s_64x256.onnx", 64, 256)
    matcher = OnnxMatcher(path, threads=1)
    reference = las2.StereoMatcher(model_s, optimize=False)
    left, right = sample_pair(64, 256)
    for height, width in ((64, 256), (40, 230), (33, 225)):  # all pad to 64×256
        lv, rv = left[0, :, :height, :width].transpose(1, 2, 0), right[0, :, :height, :width].transpose(1, 2, 0)
        got, expected = matcher.predict(lv, rv), reference.predict(lv, rv)
        assert got.disparity.shape == (height, width)
        assert np.abs(got.disparity - expected.disparity).max() <= 1e-3, (height, width)
    with pytest.raises(InputError, match="needs a 64×224 graph"):
        matcher.predict(left[0, :, :50, :200].transpose(1, 2, 0), right[0, :, :50, :200].transpose(1, 2, 0))
    # --scale works through the graph too when the scaled size is one it serves
    big_l = left[0].transpose(1, 2, 0).repeat(2, axis=0).repeat(2, axis=1)[:, :460]
    big_r = right[0].transpose(1, 2, 0).repeat(2, axis=0).repeat(2, axis=1)[:, :460]
    scaled = matcher.predict(big_l, big_r, scale=0.5)  # 128×460 → 64×230 → InputPadder's 64×256
    assert scaled.disparity.shape == (128, 460) and np.isfinite(scaled.disparity).all()


def test_export_rejects_bad_sizes_and_opsets(model_s, tmp_path):
    with pytest.raises(InputError, match="multiples of 32"):
        export_onnx(model_s, tmp_path / "x.onnx", 70, 256)
    with pytest.raises(InputError, match="opset"):
        export_onnx(model_s, tmp_path / "x.onnx", 64, 256, opset=13)
    with pytest.raises(InputError, match="dynamic"):
        export_onnx(model_s, tmp_path / "x.onnx", 64, 128, dynamic=True)
    with pytest.raises(InputError, match="fp16"):
        export_onnx(model_s, tmp_path / "x.onnx", 64, 256, opset=17, fp16=True, graph_ops=False)
    with pytest.raises(InputError, match="TorchScript exporter writes opset 20 at most"):
        export_onnx(model_s, tmp_path / "x.onnx", 64, 256, opset=21, exporter="torchscript")


@pytest.mark.parametrize(
    ("opset", "extra", "expected"),
    [
        (17, {}, "torchscript"),
        (18, {}, "torchscript"),
        (20, {}, "torchscript"),
        (21, {}, "dynamo"),
        (18, {"fp16": True, "graph_ops": False}, "dynamo"),
    ],
)
def test_auto_exporter_choice(model_s, tmp_path, monkeypatch, opset, extra, expected):
    """auto: the TorchScript exporter up to opset 20 (faster onnxruntime graphs), dynamo above or where needed."""
    import las2.deploy.onnx as onnx_module
    from las2.errors import Las2Error

    def refuse(*args, **kwargs):
        raise RuntimeError("not exporting in this test")

    monkeypatch.setattr(onnx_module, "_export_torchscript", refuse)
    monkeypatch.setattr(onnx_module, "_export_dynamo", refuse)
    monkeypatch.setattr(onnx_module, "_require_onnx", lambda exporter: None)
    with pytest.raises(Las2Error, match=rf"\({expected} exporter\)"):
        export_onnx(model_s, tmp_path / "x.onnx", 64, 256, opset=opset, **extra)


def test_fp16_export_of_h_is_refused_with_advice(tmp_path):
    import las2

    if "las2-h" not in las2.list_models():
        pytest.skip("las2-h is not registered")
    with pytest.raises(InputError, match="trtexec --fp16"):
        export_onnx(las2.create_model("las2-h"), tmp_path / "h.onnx", 64, 256, fp16=True)


def test_onnx_matcher_rejects_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such ONNX file"):
        OnnxMatcher(tmp_path / "missing.onnx")
