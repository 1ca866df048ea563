"""Process-group setup for ``torchrun`` (single node or multi-node rendezvous) and small collectives.

``torchrun --nproc_per_node N -m las2.cli train CONFIG.yaml ...`` (or ``torchrun ... $(which las2) train ...``) sets
``RANK``, ``LOCAL_RANK``, ``WORLD_SIZE``, ``MASTER_ADDR``/``MASTER_PORT``; :func:`setup` then joins the group
with NCCL on CUDA and gloo on the CPU. Multi-node runs use torchrun's rendezvous options
(``--nnodes 2 --rdzv_backend c10d --rdzv_endpoint HOST:PORT``) unchanged. Without those variables everything
runs in one process and the collectives below are no-ops.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn


@dataclass
class DistInfo:
    """Where this process sits: global ``rank`` of ``world_size``, ``local_rank`` on its node, its device."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    initialized_here: bool = False

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` → this process's CUDA device when available, else CPU; ``cuda`` → ``cuda:local_rank``
    (:func:`las2.devices.resolve_torch_device`)."""
    from las2.devices import resolve_torch_device

    return resolve_torch_device(name, local_rank=local_rank)


def setup(device: str = "auto") -> DistInfo:
    """Join the process group when launched by torchrun (env:// rendezvous); returns this process's info."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = resolve_device(device, local_rank)
    info = DistInfo(rank, world, local_rank, dev)
    if world > 1 and not dist.is_initialized():
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo")
        info.initialized_here = True
    return info


def teardown(info: DistInfo) -> None:
    """Leave the process group if :func:`setup` created it."""
    if info.initialized_here and dist.is_initialized():
        dist.destroy_process_group()


def _active() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def all_reduce_sum(value: torch.Tensor) -> torch.Tensor:
    """Sum over processes (returns a new tensor; identity in one process)."""
    value = value.clone()
    if _active():
        dist.all_reduce(value, op=dist.ReduceOp.SUM)
    return value


def any_flag(flag: bool, device: torch.device) -> bool:
    """True when any process raised ``flag`` (used so that all ranks stop at the same step)."""
    if not _active():
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def gather_objects(obj: object) -> list[object]:
    """Every process's ``obj`` (a list of length world size; ``[obj]`` in one process)."""
    if not _active():
        return [obj]
    out: list[object] = [None] * dist.get_world_size()
    dist.all_gather_object(out, obj)
    return out


def barrier() -> None:
    if _active():
        dist.barrier()


def _dense(tensor: torch.Tensor) -> bool:
    """Whether a strided tensor covers one block of memory without gaps or overlaps (in any axis order)."""
    expected = 1
    for stride, size in sorted((st, n) for n, st in zip(tensor.shape, tensor.stride(), strict=True) if n != 1):
        if stride != expected:
            return False
        expected *= size
    return True


def _same_layout(grad: torch.Tensor, param: torch.Tensor) -> bool:
    """Whether ``grad`` addresses its elements as ``param`` does: equal strides on every axis longer than 1
    (the stride of a length-1 axis never enters an address)."""
    return all(n == 1 or a == b for n, a, b in zip(param.shape, grad.stride(), param.stride(), strict=True))


def match_gradient_strides(model: nn.Module) -> list[Any]:
    """Give every parameter with a length-1 axis its gradient in the parameter's own strides.

    DistributedDataParallel copies each gradient into a bucket view built with the parameter's strides and
    compares all strides, those of length-1 axes too. Autograd leaves a length-1 axis's stride free: the
    gradient of a C×1×1×k weight used through ``transpose(2, 3)`` (the transposed strip convolutions of the
    cost aggregation), or of any such weight in channels-last memory, comes back with other strides on that
    axis, the same memory order. Restriding it costs nothing (a view of the same storage), keeps the copy into
    the bucket a plain one and avoids torch's "Grad strides do not match bucket view strides" warning. A
    gradient in another memory order is left to autograd, which copies it into the parameter's layout.

    Call it on the module that DDP wraps, after any change of memory format, before building DDP.
    Returns the hook handles (``handle.remove()`` undoes it).
    """
    handles = []
    for param in model.parameters():
        if not param.requires_grad or 1 not in param.shape or not _dense(param):
            continue

        def restride(grad: torch.Tensor, param: torch.Tensor = param) -> torch.Tensor:
            if grad.stride() == param.stride() or grad.layout != torch.strided or not _same_layout(grad, param):
                return grad
            return grad.as_strided(grad.shape, param.stride(), grad.storage_offset())

        handles.append(param.register_hook(restride))
    return handles
