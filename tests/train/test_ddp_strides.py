"""DDP gets every gradient in its bucket's layout: no "Grad strides do not match bucket view strides" warning.

The weights at stake have a length-1 axis (C×1×1×k strips used through ``transpose(2, 3)``, as the transposed
strip convolutions of LAS2's cost aggregation are): autograd returns their gradients with other strides on that
axis.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

pytestmark = pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed is not available")

SCRIPT = """
import sys, warnings
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from las2.train.distributed import match_gradient_strides

torch.set_num_threads(1)


class Strips(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(4, 8, 3, padding=1)
        self.strip = nn.Parameter(torch.randn(8, 1, 1, 5))  # C×1×1×k, used as a k×1 kernel

    def forward(self, x):
        x = self.conv(x).transpose(2, 3)
        return F.conv2d(x, self.strip.transpose(2, 3), padding=(2, 0), groups=8).transpose(2, 3)


def grads(model, x):
    model.zero_grad(set_to_none=True)
    model(x).square().mean().backward()
    return {n: p.grad.clone() for n, p in model.named_parameters()}


def case(align, channels_last):
    torch.manual_seed(0)
    model = Strips()
    x = torch.randn(2, 4, 12, 20)
    if channels_last:
        model, x = model.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
    reference = grads(model, x)
    if align:
        match_gradient_strides(model)
    ddp = DistributedDataParallel(model)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(2):
            got = grads(ddp, x)
    for name, param in model.named_parameters():
        torch.testing.assert_close(got["module." + name], reference[name], rtol=1e-6, atol=1e-7)
        if align:
            assert got["module." + name].stride() == param.stride(), name
    return "WARNED" if any("Grad strides do not match" in str(w.message) for w in caught) else "QUIET"


dist.init_process_group("gloo", init_method=f"file://{sys.argv[1]}", rank=0, world_size=1)
# torch warns once per process: the aligned cases first, the plain one (which must warn) last
print(case(True, False), case(True, True), case(False, False))
dist.destroy_process_group()
"""


def test_gradients_match_the_bucket_layout(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "store")], capture_output=True, text=True, timeout=120, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    contiguous, channels_last, plain = proc.stdout.split()[-3:]
    assert contiguous == channels_last == "QUIET"
    assert plain == "WARNED"  # without match_gradient_strides torch warns: the case does arise
