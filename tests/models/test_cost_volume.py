"""The correlation volume's hand-written backward against autograd through the plain operations, and the
correlation component's variants against the reference volume."""

from __future__ import annotations

import pytest
import torch

from las2.models.cost_volume import (
    CORRELATION_METHODS,
    Correlation,
    correlation_band,
    correlation_gather,
    correlation_inplace,
    correlation_volume,
)

CL = torch.channels_last


def _grads(backward: str, left: torch.Tensor, right: torch.Tensor, grad: torch.Tensor, num_disp: int):
    l_in, r_in = left.clone().requires_grad_(True), right.clone().requires_grad_(True)
    out = correlation_volume(l_in, r_in, num_disp, backward=backward)
    out.backward(grad)
    return out.detach(), l_in.grad, r_in.grad


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("num_disp", [5, 12])  # 12 > width: hypotheses beyond the image contribute nothing
def test_fused_backward_matches_autograd(channels_last: bool, num_disp: int) -> None:
    torch.manual_seed(0)
    left, right = torch.randn(2, 6, 4, 9, dtype=torch.float64), torch.randn(2, 6, 4, 9, dtype=torch.float64)
    if channels_last:
        left, right = left.to(memory_format=torch.channels_last), right.to(memory_format=torch.channels_last)
    grad = torch.randn(2, num_disp, 4, 9, dtype=torch.float64)
    ref = _grads("autograd", left, right, grad, num_disp)
    new = _grads("fused", left, right, grad, num_disp)
    assert torch.equal(ref[0], new[0])  # same forward
    torch.testing.assert_close(new[1].double(), ref[1], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(new[2].double(), ref[2], rtol=1e-6, atol=1e-6)


def test_fused_backward_in_row_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Band matrices built a few image rows at a time give the gradients of one pass over all rows."""
    import las2.models.cost_volume as cost_volume

    torch.manual_seed(3)
    left, right = torch.randn(2, 6, 5, 9, dtype=torch.float64), torch.randn(2, 6, 5, 9, dtype=torch.float64)
    grad = torch.randn(2, 4, 5, 9, dtype=torch.float64)
    ref = _grads("autograd", left, right, grad, 4)
    monkeypatch.setattr(cost_volume, "BAND_BACKWARD_ELEMENTS", 3 * 9 * 13)  # 3 of the 10 rows per chunk
    new = _grads("fused", left, right, grad, 4)
    torch.testing.assert_close(new[1], ref[1], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(new[2], ref[2], rtol=1e-9, atol=1e-9)


def test_fused_backward_gradcheck() -> None:
    torch.manual_seed(1)
    left = torch.randn(1, 3, 2, 6, dtype=torch.float64, requires_grad=True)
    right = torch.randn(1, 3, 2, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: correlation_volume(a, b, 4), (left, right))


def test_bf16_gradients_accumulate_in_fp32() -> None:
    """bf16 features: the fused gradient is the exact gradient rounded once to bf16 (autograd's bf16 running
    sums over the hypotheses match it on only about 40 % of the elements)."""
    torch.manual_seed(2)
    left, right = torch.randn(1, 16, 3, 40).bfloat16(), torch.randn(1, 16, 3, 40).bfloat16()
    grad = torch.randn(1, 24, 3, 40).bfloat16()
    exact = _grads("autograd", left.double(), right.double(), grad.double(), 24)
    fused = _grads("fused", left, right, grad, 24)
    for got, want in zip(fused[1:], exact[1:], strict=True):
        assert got.dtype == torch.bfloat16
        assert (got == want.bfloat16()).float().mean() > 0.99


def test_no_graph_without_grad() -> None:
    left, right = torch.randn(1, 4, 2, 8), torch.randn(1, 4, 2, 8)
    out = correlation_volume(left, right, 3)
    assert out.grad_fn is None and out.shape == (1, 3, 2, 8)
    with pytest.raises(ValueError, match="backward"):
        correlation_volume(left, right, 3, backward="nope")


@pytest.mark.parametrize("fn", [correlation_band, correlation_inplace, correlation_gather])
@pytest.mark.parametrize("shape", [(2, 8, 5, 64), (1, 40, 6, 20)], ids=["w>D", "w<D"])
@pytest.mark.parametrize("channels_last", [False, True])
def test_correlation_variants_match_reference(fn, shape, channels_last):
    torch.manual_seed(0)
    left, right = torch.randn(shape), torch.randn(shape)
    expected = correlation_volume(left, right, 48)
    if channels_last:
        left, right = left.contiguous(memory_format=CL), right.contiguous(memory_format=CL)
    out = fn(left, right, 48)
    assert out.shape == expected.shape
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)
    # zero where x < d, as in the model
    assert out[:, 10, :, :10].abs().max() == 0


@pytest.mark.parametrize("tile", [1, 7, 12, 40, 64])
def test_correlation_band_any_tile_width(tile):
    torch.manual_seed(0)
    left = torch.randn(2, 16, 3, 40).contiguous(memory_format=CL)
    right = torch.randn(2, 16, 3, 40).contiguous(memory_format=CL)
    out = correlation_band(left, right, 12, columns_per_tile=tile)
    torch.testing.assert_close(out, correlation_volume(left, right, 12), rtol=0, atol=1e-5)


@pytest.mark.parametrize("method", CORRELATION_METHODS)
@pytest.mark.parametrize("channels_last", [False, True])
def test_correlation_component_methods(method, channels_last):
    torch.manual_seed(0)
    left, right = torch.randn(1, 16, 3, 40), torch.randn(1, 16, 3, 40)
    component = Correlation(method, channels_last=channels_last)
    out = component(left, right, 12)
    expected = correlation_volume(left, right, 12)
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)
    fmt = CL if channels_last else torch.contiguous_format
    assert out.is_contiguous(memory_format=fmt)
    if method == "reference" and not channels_last:
        assert torch.equal(out, expected)
    assert not list(component.parameters()) and not component.state_dict()
    assert method in repr(component)


def test_correlation_component_checks_its_method():
    with pytest.raises(ValueError, match="correlation method"):
        Correlation("unfold")
