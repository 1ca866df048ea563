"""Losses for the pixels a pseudo-label leaves out (stage 3, real pairs): edge-aware smoothness and
photometric reconstruction.

Both take the full-resolution left-view disparity ``disp`` (float B×1×H×W, px; left pixel x matches right
pixel x − d) and the images ``left``, ``right`` (float B×3×H×W in 0..255, as the model sees them). Each returns a
0-dim float32 mean over the pixels it scores, and a per-sample weight ``weight`` (float B, 0 or 1) selects the
samples that count (the real pairs of a mixed batch). With no selected sample the loss is an exact 0 that still
carries a gradient of 0, so every process of a DDP run runs the same backward.

- :func:`edge_aware_smoothness`: ``mean(|∂x d̂| e^(−α|∂x I|) + |∂y d̂| e^(−α|∂y I|))`` with ``d̂ = d / mean(d)``
  per sample (so the term cannot shrink by shrinking the disparity) and ``|∂I|`` the mean over the channels of
  the image gradient of ``left / 255`` (0..1). ``α`` (``edge_scale``) sets how sharply an image edge frees the
  disparity; α = 1 is the plain ``exp(−|∇I|)`` weight.
- :func:`photometric_loss`: the right view warped to the left by ``disp`` (bilinear, along the row),
  ``ρ = w_ssim (1 − SSIM) / 2 + (1 − w_ssim) |I_L − Ĩ_R|`` per pixel (channel mean, images in 0..1, SSIM over
  3×3 windows), averaged over the pixels that :func:`visible_mask` keeps: the match lies inside the right image
  and no other pixel of the row lands on it from nearer (an occlusion test on the predicted disparity alone).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _sample_weight(weight: torch.Tensor | None, batch: int, like: torch.Tensor) -> torch.Tensor:
    if weight is None:
        return torch.ones(batch, device=like.device, dtype=torch.float32)
    weight = weight.to(device=like.device, dtype=torch.float32).reshape(-1)
    if weight.numel() != batch:
        raise ValueError(f"sample weight has {weight.numel()} entries for a batch of {batch}")
    return weight


def _weighted_mean(per_pixel: torch.Tensor, keep: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``Σ_b w_b Σ_px keep·ρ / Σ_b w_b Σ_px keep`` (0 when nothing is kept)."""
    w = weight.view(-1, 1, 1, 1) * keep.float()
    return (per_pixel * w).sum() / w.sum().clamp(min=1.0)


def image_gradients(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences of a B×C×H×W map: ``(∂x: B×C×H×(W−1), ∂y: B×C×(H−1)×W)``."""
    return image[..., :, 1:] - image[..., :, :-1], image[..., 1:, :] - image[..., :-1, :]


def edge_aware_smoothness(
    disp: torch.Tensor,
    left: torch.Tensor,
    *,
    edge_scale: float = 10.0,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """First-order edge-aware smoothness of the mean-normalised disparity (see the module docstring).

    ``disp``: B×1×H×W px; ``left``: B×3×H×W in 0..255; ``edge_scale``: α; ``weight``: B (0/1) or None.
    """
    d = disp.float()
    d = d / d.mean(dim=(2, 3), keepdim=True).clamp(min=1e-3)
    dx, dy = image_gradients(d)
    ix, iy = image_gradients(left.float() / 255.0)
    wx = torch.exp(-edge_scale * ix.abs().mean(1, keepdim=True))
    wy = torch.exp(-edge_scale * iy.abs().mean(1, keepdim=True))
    w = _sample_weight(weight, d.shape[0], d)
    sx = _weighted_mean(dx.abs() * wx, torch.ones_like(dx, dtype=torch.bool), w)
    sy = _weighted_mean(dy.abs() * wy, torch.ones_like(dy, dtype=torch.bool), w)
    return sx + sy


def warp_right_to_left(right: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """``Ĩ_R(x, y) = I_R(x − d(x, y), y)``: B×C×H×W, bilinear, zeros outside (differentiable in ``disp``)."""
    b, _, h, w = right.shape
    xs = torch.arange(w, device=disp.device, dtype=torch.float32).view(1, 1, 1, w) - disp.float()
    ys = torch.arange(h, device=disp.device, dtype=torch.float32).view(1, 1, h, 1).expand_as(xs)
    grid = torch.stack((2.0 * xs / max(w - 1, 1) - 1.0, 2.0 * ys / max(h - 1, 1) - 1.0), dim=-1)
    return F.grid_sample(
        right.float(), grid.view(b, h, w, 2), mode="bilinear", padding_mode="zeros", align_corners=True
    )


@torch.no_grad()
def visible_mask(disp: torch.Tensor, margin: float = 0.5) -> torch.Tensor:
    """Left pixels whose match is visible in the right view: bool B×1×H×W.

    A pixel x lands at ``u(x) = x − d(x)``. It is kept when ``0 ≤ u(x) ≤ W − 1`` and no pixel to its right lands
    at or left of it (``u(x') > u(x) − margin`` for every x' > x): a nearer surface to the right would cover its
    match.
    """
    w = disp.shape[-1]
    u = torch.arange(w, device=disp.device, dtype=torch.float32).view(1, 1, 1, w) - disp.float()
    inside = (u >= 0) & (u <= w - 1)
    flipped = torch.flip(u, dims=(-1,))
    right_min = torch.flip(torch.cummin(flipped, dim=-1).values, dims=(-1,))  # min over x' ≥ x
    after = torch.cat((right_min[..., 1:], torch.full_like(right_min[..., :1], float("inf"))), dim=-1)
    return inside & (after > u - margin)


def ssim(a: torch.Tensor, b: torch.Tensor, c1: float = 0.01**2, c2: float = 0.03**2) -> torch.Tensor:
    """Structural similarity of two B×C×H×W maps in 0..1 over 3×3 windows (reflect-padded), B×C×H×W."""
    a, b = F.pad(a, (1, 1, 1, 1), mode="reflect"), F.pad(b, (1, 1, 1, 1), mode="reflect")
    mu_a, mu_b = F.avg_pool2d(a, 3, 1), F.avg_pool2d(b, 3, 1)
    var_a = F.avg_pool2d(a * a, 3, 1) - mu_a * mu_a
    var_b = F.avg_pool2d(b * b, 3, 1) - mu_b * mu_b
    cov = F.avg_pool2d(a * b, 3, 1) - mu_a * mu_b
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    den = (mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2)
    return (num / den).clamp(-1.0, 1.0)


def photometric_loss(
    disp: torch.Tensor,
    left: torch.Tensor,
    right: torch.Tensor,
    *,
    ssim_weight: float = 0.85,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """SSIM + L1 reconstruction error of the left view from the right one, over visible pixels.

    ``disp``: B×1×H×W px; ``left``, ``right``: B×3×H×W in 0..255; ``weight``: B (0/1) or None.
    """
    il, ir = left.float() / 255.0, right.float() / 255.0
    warped = warp_right_to_left(ir, disp)
    l1 = (il - warped).abs().mean(1, keepdim=True)
    dssim = ((1.0 - ssim(il, warped)) / 2.0).mean(1, keepdim=True)
    per_pixel = ssim_weight * dssim + (1.0 - ssim_weight) * l1
    keep = visible_mask(disp)
    return _weighted_mean(per_pixel, keep, _sample_weight(weight, disp.shape[0], disp))
