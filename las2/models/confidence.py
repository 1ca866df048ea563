"""The confidence map of the LAS2 models, from the 1/4-resolution cost-volume softmax.

Every path that returns a confidence (``LAS2.infer``, ``LAS2H.infer``, the fast inference copy, the LAS2-H export
graph and so the ONNX graphs) calls :func:`confidence_map`, so they all give the same map.

Definition. At each 1/4-resolution pixel the softmax over the D disparity hypotheses is a distribution p_d with
mean μ (the soft-argmax estimate). Its standard deviation σ = sqrt(Σ_d p_d (d − μ)²), in hypotheses
(1 hypothesis = 4 px at full resolution), measures how spread or multi-modal the matching cost is, and the
confidence is exp(−σ): 1 for a single sharp peak, 0.37 at σ = 1 hypothesis (4 px), near 0 for a flat or
two-peaked cost. It is then smoothed with the separable [1, 2, 1] / 4 filter at 1/4 resolution and resized
bilinearly (``align_corners=False``) to the input resolution.

Why the smoothing. The aggregation decoder's stride-2 transposed convolutions (kernel 3) make the sharpness of
the softmax alternate between even and odd 1/4-resolution rows and columns; resized, that is an 8-px dot grid.
The binomial filter has a zero at exactly that frequency (the 1/4 grid's Nyquist frequency) and removes it;
being symmetric it does not shift edges.

Why σ rather than the probability mass near the estimate: on the real-mix pairs (``las2 eval --confidence``,
:mod:`las2.eval.sparsification`), ranking pixels by σ gives a lower sparsification AUC (0.78 px, against 0.84
for the mass within ±1 hypothesis smoothed the same way and 0.91 unsmoothed; random removal 1.30, oracle 0.32),
and its values spread over [0, 1] instead of crowding near 1 (README, "Confidence").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def matching_spread(prob: Tensor, disparity: Tensor) -> Tensor:
    """Standard deviation of the disparity distribution, in hypotheses (quarter-resolution pixels).

    Args:
        prob: B×D×h×w probabilities (softmax over D).
        disparity: B×1×h×w its mean (the soft-argmax estimate), in hypotheses.
    Returns:
        float32 B×1×h×w σ ≥ 0.
    """
    prob = prob.float()
    if prob.shape[1] > 1 and prob.is_contiguous(memory_format=torch.channels_last):
        # Channels-last probabilities (the fast inference path): the same sum over contiguous pixel rows.
        rows = prob.permute(0, 2, 3, 1)  # B×h×w×D, a contiguous view
        values = torch.arange(prob.shape[1], device=prob.device).to(prob.dtype)
        deviation = values - disparity.float().permute(0, 2, 3, 1)  # B×h×w×D, squared and weighted in place
        return deviation.square_().mul_(rows).sum(dim=3).sqrt().unsqueeze(1)
    values = torch.arange(prob.shape[1], device=prob.device).to(prob.dtype).view(1, -1, 1, 1)
    deviation = values - disparity.float()  # the only B×D×h×w temporary: squared and weighted in place
    variance = deviation.square_().mul_(prob).sum(dim=1, keepdim=True)
    return variance.sqrt()


def smooth_binomial(x: Tensor) -> Tensor:
    """Separable [1, 2, 1] / 4 filter over H and W of a B×C×h×w map, borders replicated (same shape)."""
    p = F.pad(x, (1, 1, 1, 1), mode="replicate")
    p = 0.25 * p[..., :-2] + 0.5 * p[..., 1:-1] + 0.25 * p[..., 2:]
    return 0.25 * p[..., :-2, :] + 0.5 * p[..., 1:-1, :] + 0.25 * p[..., 2:, :]


def quarter_confidence(prob: Tensor, disparity: Tensor) -> Tensor:
    """exp(−σ) (see :func:`matching_spread`), smoothed by :func:`smooth_binomial`: float32 B×1×h×w in [0, 1]."""
    return smooth_binomial(torch.exp(-matching_spread(prob, disparity)))


def confidence_map(prob: Tensor, disparity: Tensor, size: tuple[int, int] | torch.Size) -> Tensor:
    """The confidence of a soft-argmax disparity at full resolution (the module docstring defines it).

    Args:
        prob: B×D×h×w softmax over the D disparity hypotheses at 1/4 resolution.
        disparity: B×1×h×w soft-argmax estimate of ``prob``, in hypotheses (quarter-resolution pixels).
        size: output (H, W), normally the input image size.
    Returns:
        float32 B×1×H×W in [0, 1].
    """
    return upsample_confidence(quarter_confidence(prob, disparity), size)


def upsample_confidence(quarter: Tensor, size: tuple[int, int] | torch.Size) -> Tensor:
    """:func:`quarter_confidence` B×1×h×w → float32 B×1×H×W in [0, 1] (bilinear, clamped in place): the last
    step of :func:`confidence_map`, which a model may run last to keep the full-resolution map short-lived."""
    conf = F.interpolate(quarter, size=tuple(size), mode="bilinear", align_corners=False)
    return conf.clamp_(0.0, 1.0)
