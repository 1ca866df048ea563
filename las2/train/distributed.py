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

import torch
import torch.distributed as dist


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
