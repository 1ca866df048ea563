"""The correlation volume's hand-written backward against autograd through the plain operations."""

from __future__ import annotations

import pytest
import torch

from las2.models.cost_volume import correlation_volume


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
