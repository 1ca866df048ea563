"""Training losses of the three LAS2 stages.

All disparities are B×1×H×W tensors in full-resolution pixels. A *supervision mask* (bool, same shape) selects
the pixels that count. Every masked loss is **normalised by the number of selected pixels in the whole batch**
(not by a per-image mean): ``loss = Σ_pixels mask·ℓ / Σ_pixels mask``. The trainer passes ``denom`` explicitly
so that gradient accumulation and several processes give the same value as one big batch.

Stage 1 (supervised, S/M/L): ``smooth_l1(final)`` with β = 1 px over pixels with 0 < gt < max_disp (192)
plus ``aux_weight ×`` the same term for every further prediction (for S/M/L the bilinearly upsampled
quarter-resolution estimate). The paper states only the final term, so the presets use ``aux_weight = 0``;
a non-zero value is an *auxiliary term of this implementation* (it supervises the regression directly).

Stage 1 (LAS2-H, ``mode="sequence"``): ``smooth_l1(initial) + Σ_{k=1..n} γ^(n−k) · L1(D_k)`` with γ = 0.9,
where D_n is the last iteration (list index 0) and the initial estimate is the last list entry.

Stage 2: ``1 − mean_pixels cos(f_student, f_teacher)`` per feature level (cosine over channels), averaged over
the levels used and over both views.

Stage 3: the per-pixel loss ℓ (smooth-L1, or L1 for the iterations of H) is clamped, ``Σ M·min(ℓ, τ) / Σ M``
with τ = 10 px and M the pseudo-label validity mask; pixels whose error exceeds τ give no gradient.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

PIXEL_LOSSES = ("smooth_l1", "l1")


def supervision_mask(gt: torch.Tensor, valid: torch.Tensor | None = None, max_disp: float = 192.0) -> torch.Tensor:
    """Pixels that supervise: finite ``gt`` with ``0 < gt < max_disp`` and ``valid`` (when given).

    ``gt``: float B×1×H×W px; ``valid``: bool B×1×H×W or None. Returns bool B×1×H×W.
    """
    mask = torch.isfinite(gt) & (gt > 0) & (gt < max_disp)
    if valid is not None:
        mask = mask & valid.bool()
    return mask


def pixel_loss(pred: torch.Tensor, gt: torch.Tensor, kind: str = "smooth_l1") -> torch.Tensor:
    """Per-pixel loss between ``pred`` and ``gt`` (same shape, px): smooth-L1 (β = 1 px) or L1."""
    if kind == "smooth_l1":
        return F.smooth_l1_loss(pred, gt, reduction="none", beta=1.0)
    if kind == "l1":
        return (pred - gt).abs()
    raise ValueError(f"unknown pixel loss {kind!r}; expected one of {PIXEL_LOSSES}")


def masked_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    mask: torch.Tensor,
    *,
    kind: str = "smooth_l1",
    clamp: float | None = None,
    denom: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """``Σ mask · min(ℓ(pred, gt), clamp) / denom`` as a 0-dim float32 tensor.

    ``denom`` defaults to the number of selected pixels (at least 1). Pixels outside the mask never produce
    NaN gradients, even when ``gt`` holds inf or NaN there.
    """
    pred = pred.float()
    gt = torch.where(mask, gt.float(), pred.detach())
    per = pixel_loss(pred, gt, kind)
    if clamp is not None:
        per = per.clamp(max=float(clamp))
    total = torch.where(mask, per, torch.zeros_like(per)).sum()
    if denom is None:
        denom = mask.sum().clamp(min=1)
    return total / denom


def disparity_loss(
    preds: Sequence[torch.Tensor],
    gt: torch.Tensor,
    mask: torch.Tensor,
    *,
    mode: str = "final",
    aux_weight: float = 0.0,
    gamma: float = 0.9,
    clamp: float | None = None,
    denom: torch.Tensor | float | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Disparity loss over a model's prediction list (index 0 = final).

    ``mode="final"``: ``smooth_l1(preds[0]) + aux_weight · Σ_{i≥1} smooth_l1(preds[i])``.
    ``mode="sequence"`` (LAS2-H): ``smooth_l1(preds[-1]) + Σ_{i=0}^{n−1} γ^i · L1(preds[i])`` with
    n = len(preds) − 1, i.e. ``γ^(n−k)`` for iteration k = n − i.
    ``clamp`` (stage 3: τ = 10) clamps each per-pixel term before the masked sum.
    Returns ``(total, parts)``; parts holds the detached individual terms for logging.
    """
    if not preds:
        raise ValueError("empty prediction list")
    parts: dict[str, torch.Tensor] = {}

    def term(p: torch.Tensor, kind: str) -> torch.Tensor:
        return masked_loss(p, gt, mask, kind=kind, clamp=clamp, denom=denom)

    if mode == "final":
        total = term(preds[0], "smooth_l1")
        parts["final"] = total.detach()
        if aux_weight and len(preds) > 1:
            aux = sum(term(p, "smooth_l1") for p in preds[1:])
            parts["aux"] = aux.detach()
            total = total + aux_weight * aux
    elif mode == "sequence":
        if len(preds) < 2:
            raise ValueError("the sequence loss needs at least one iteration and the initial estimate")
        init = term(preds[-1], "smooth_l1")
        parts["init"] = init.detach()
        iters = sum(gamma**i * term(p, "l1") for i, p in enumerate(preds[:-1]))
        parts["iters"] = iters.detach()
        total = init + iters
    else:
        raise ValueError(f"unknown disparity loss mode {mode!r}; expected 'final' or 'sequence'")
    return total, parts


def feature_alignment_loss(
    student: Sequence[torch.Tensor],
    teacher: Sequence[torch.Tensor],
    levels: Sequence[int] | None = None,
) -> torch.Tensor:
    """``mean_levels (1 − mean_pixels cos(student_l, teacher_l))``; the cosine is taken over channels.

    ``student``, ``teacher``: lists of B×C_l×h_l×w_l maps of equal shapes; the teacher is detached.
    ``levels`` picks list indices (default: all). Returns a 0-dim float32 tensor in [0, 2].
    """
    idx = list(range(len(student))) if levels is None else list(levels)
    if not idx:
        raise ValueError("no feature levels selected")
    losses = []
    for i in idx:
        s, t = student[i].float(), teacher[i].detach().float()
        if s.shape != t.shape:
            raise ValueError(f"feature level {i}: student {tuple(s.shape)} vs teacher {tuple(t.shape)}")
        cos = F.cosine_similarity(s, t, dim=1, eps=1e-8)
        losses.append(1.0 - cos.mean())
    return torch.stack(losses).mean()


@torch.no_grad()
def endpoint_error(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |pred − gt| in px over ``mask`` (0 when the mask is empty), for logging."""
    diff = torch.where(mask, (pred.float() - torch.where(mask, gt.float(), 0.0)).abs(), 0.0)
    return diff.sum() / mask.sum().clamp(min=1)
