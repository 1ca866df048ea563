"""LAS2-H with its export components (GatherEncoding, MergedGateUpdateBlock) against the model's own inference."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F

import las2
from las2.deploy.fuse import fold_batchnorm
from las2.deploy.inference import EXPORT_OPTIONS
from las2.models.cost_volume import groupwise_correlation
from las2.models.lookup import (
    GatherEncoding,
    GatherEncodingVolume,
    GeometryEncodingVolume,
    _sample,
    column_index,
    gather_linear,
    pool_pairs,
)
from las2.models.update import MergedGateUpdateBlock


def test_gather_linear_matches_grid_sample_lookup_inside_and_outside():
    torch.manual_seed(0)
    n_pix, channels, n = 50, 3, 17
    volume = torch.randn(n_pix, channels, n)
    positions = torch.empty(n_pix, 1, 9).uniform_(-3.0, n + 2.0)
    positions[0, 0] = torch.tensor([-1.0, -0.5, 0.0, 1.0, 7.25, n - 1.5, n - 1.0, n - 0.5, n + 0.0])
    ref = _sample(volume.unsqueeze(2), positions.unsqueeze(-1)).squeeze(2)  # N×C×T
    out = gather_linear(volume, positions)
    assert out.shape == (n_pix, channels, 9)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    # fully outside: zero; on a sample: the sample
    assert out[0, :, 0].abs().max() == 0 and out[0, :, -1].abs().max() == 0
    torch.testing.assert_close(out[0, :, 3], volume[0, :, 1])


def test_gather_volume_lookup_matches_grid_sample_volume():
    g = torch.Generator().manual_seed(2)
    b, h, w = 2, 3, 16
    left, right = torch.randn(b, 40, h, w, generator=g), torch.randn(b, 40, h, w, generator=g)
    group_volume = groupwise_correlation(left, right, 48, 8)
    disp = torch.rand(b, 1, h, w, generator=g) * 60 - 6
    taps = torch.linspace(-4, 4, 9).view(1, 1, 9, 1)
    ref = GeometryEncodingVolume(group_volume, left, right).lookup(disp, column_index(disp), taps)
    out = GatherEncodingVolume(group_volume, left, right).lookup(disp, column_index(disp), taps)
    assert out.shape == (b, 162, h, w)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("n", [48, 13])
def test_pool_pairs_is_avg_pool_over_column_pairs(n):
    volume = torch.randn(7, 2, 1, n)
    ref = F.avg_pool2d(volume, kernel_size=(1, 2), stride=(1, 2))
    torch.testing.assert_close(pool_pairs(volume), ref)
    torch.testing.assert_close(pool_pairs(volume.squeeze(2)), ref.squeeze(2))  # any leading shape


@pytest.fixture(scope="module")
def model_h(randomize_bn):
    torch.manual_seed(5)
    return randomize_bn(las2.create_model("las2-h"), seed=5).eval()


def _export_copy(model: torch.nn.Module) -> torch.nn.Module:
    """What export_onnx traces for H: a BatchNorm-folded copy with the export components."""
    folded = copy.deepcopy(model).eval()
    fold_batchnorm(folded)
    folded.use_inference_components(EXPORT_OPTIONS)
    return folded


@pytest.fixture(scope="module")
def graph_h(model_h):
    return _export_copy(model_h)


def _pair(height: int = 64, width: int = 256) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(7)
    left = torch.rand(1, 3, height, width, generator=generator) * 255
    return left, torch.roll(left, shifts=-6, dims=3)


def test_export_components_are_swapped_in(model_h, graph_h):
    assert isinstance(graph_h.encoding, GatherEncoding)
    assert isinstance(graph_h.update_block, MergedGateUpdateBlock)
    assert graph_h.compute_format == (None, None)
    assert type(model_h.encoding).__name__ == "GridSampleEncoding"  # the original is untouched


@pytest.mark.slow
@pytest.mark.parametrize("iters", [1, 3])
def test_graph_h_matches_model_infer(model_h, graph_h, iters):
    left, right = _pair()
    ref_disp, ref_conf = model_h.infer(left, right, iters=iters)
    disp, conf = graph_h.infer(left, right, iters=iters)
    assert disp.shape == ref_disp.shape and conf.shape == ref_conf.shape
    assert (disp - ref_disp).abs().max().item() <= 1e-3
    assert (conf - ref_conf).abs().max().item() <= 1e-5


@pytest.mark.slow
def test_graph_h_reproduces_reference(reference_h):
    model, vectors = reference_h
    disp, _ = _export_copy(model).infer(vectors["left"].float(), vectors["right"].float())
    assert (disp - vectors["test_disp"]).abs().max().item() <= 1e-3


@pytest.mark.slow
def test_h_onnx_graph_has_no_grid_sample_and_matches(model_h, tmp_path):
    pytest.importorskip("onnxruntime")
    onnx = pytest.importorskip("onnx")
    from las2.deploy.onnx import compare_onnx, export_onnx

    path = export_onnx(model_h, tmp_path / "h.onnx", 64, 256, opset=17, iters=2)
    ops = {node.op_type for node in onnx.load(str(path)).graph.node}
    assert "GridSample" not in ops and "GatherElements" in ops
    left, right = _pair()
    assert compare_onnx(path, model_h, left.numpy(), right.numpy(), iters=2, threads=1).disparity_max_abs <= 1e-3
