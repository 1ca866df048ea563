"""Folding inference-mode BatchNorm into the preceding convolution.

For a convolution y = W * x + b followed by BatchNorm in eval mode,
BN(y) = γ (y − μ) / √(σ² + ε) + β = (s W) * x + s (b − μ) + β with s = γ / √(σ² + ε) per output channel.
The folded convolution computes the same function with one layer fewer (exact up to float rounding, ~1e-6
relative). Works for ``nn.Conv2d`` (weight O×I/g×k×k) and ``nn.ConvTranspose2d`` (weight I×O/g×k×k).
"""

from __future__ import annotations

import torch
from torch import nn

_CONVS = (nn.Conv2d, nn.ConvTranspose2d)

# Modules that keep a convolution and its BatchNorm as named attributes instead of adjacent Sequential items:
# (convolution attribute, norm attribute). Matched by attribute names, so any class with this layout works.
_NAMED_PAIRS: tuple[tuple[str, str], ...] = (("proj", "norm"), ("reduction", "norm"))


@torch.no_grad()
def fold_conv_bn(conv: nn.Conv2d | nn.ConvTranspose2d, bn: nn.BatchNorm2d) -> nn.Conv2d | nn.ConvTranspose2d:
    """Fold ``bn`` (its running statistics and affine parameters) into ``conv`` in place and return ``conv``.

    The convolution gains a bias if it had none. ``bn`` must track running statistics (eval-mode BatchNorm).
    """
    if bn.running_mean is None or bn.running_var is None:
        raise ValueError("cannot fold a BatchNorm without running statistics")
    out_channels = conv.out_channels
    if bn.num_features != out_channels:
        raise ValueError(f"BatchNorm has {bn.num_features} features, the convolution {out_channels} outputs")
    dtype = conv.weight.dtype
    var = bn.running_var.double()
    mean = bn.running_mean.double()
    gamma = bn.weight.double() if bn.weight is not None else torch.ones_like(var)
    beta = bn.bias.double() if bn.bias is not None else torch.zeros_like(var)
    scale = gamma / torch.sqrt(var + bn.eps)
    weight = conv.weight.double()
    if isinstance(conv, nn.ConvTranspose2d):
        # weight: in × (out / groups) × kh × kw; output channel o of group g is column o − g·out/groups.
        groups = conv.groups
        w = weight.reshape(groups, weight.shape[0] // groups, weight.shape[1], *weight.shape[2:])
        w = w * scale.reshape(groups, 1, -1, 1, 1)
        weight = w.reshape_as(weight)
    else:
        weight = weight * scale.reshape(-1, 1, 1, 1)
    bias = conv.bias.double() if conv.bias is not None else torch.zeros_like(var)
    bias = (bias - mean) * scale + beta
    conv.weight.copy_(weight.to(dtype))
    if conv.bias is None:
        conv.bias = nn.Parameter(bias.to(dtype), requires_grad=False)
    else:
        conv.bias.copy_(bias.to(dtype))
    return conv


def fold_batchnorm(model: nn.Module) -> int:
    """Fold every eval-mode BatchNorm2d that directly follows a convolution into it, in place.

    Two layouts are recognised: adjacent items of an ``nn.Sequential`` (conv then BN), and modules that hold
    the pair as attributes ``proj``/``norm`` or ``reduction``/``norm``. Each folded BN is replaced by
    ``nn.Identity``. Call on a copy of a model in eval mode (training-mode BN uses batch statistics and cannot
    be folded). Returns the number of folded layers.
    """
    if model.training:
        raise ValueError("fold_batchnorm needs a model in eval mode (call model.eval() first)")
    folded = 0
    for module in list(model.modules()):
        if isinstance(module, nn.Sequential):
            items = list(module._modules.items())
            for (_, first), (bn_name, second) in zip(items, items[1:], strict=False):
                if isinstance(first, _CONVS) and isinstance(second, nn.BatchNorm2d):
                    fold_conv_bn(first, second)
                    module._modules[bn_name] = nn.Identity()
                    folded += 1
        for conv_attr, bn_attr in _NAMED_PAIRS:
            conv = module._modules.get(conv_attr)
            bn = module._modules.get(bn_attr)
            if isinstance(conv, _CONVS) and isinstance(bn, nn.BatchNorm2d):
                fold_conv_bn(conv, bn)
                module._modules[bn_attr] = nn.Identity()
                folded += 1
    return folded


def count_batchnorms(model: nn.Module) -> int:
    """Number of BatchNorm layers left in ``model`` (0 after a complete :func:`fold_batchnorm`)."""
    return sum(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in model.modules())
