"""Data-parallel training over processes with torch.distributed (launched by ``torchrun``).

Each rank simulates its own envs and collects its own rollout; ranks start from rank 0's weights,
average their gradients before every optimizer step, sum their observation statistics and
average their KL estimates, so every rank holds the same policy, normalizer and learning rate at
all times.  With one process every operation is the identity.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterable

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class Distributed:
    """This process's place in the group; ``world_size == 1`` means no torch.distributed at all."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0 writes logs, checkpoints and the report."""
        return self.rank == 0

    def all_reduce_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        if self.enabled:
            tensor = tensor.clone()
            dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
        return tensor

    def all_reduce_mean(self, tensor: torch.Tensor) -> torch.Tensor:
        return self.all_reduce_sum(tensor) / self.world_size if self.enabled else tensor

    def average_gradients(self, parameters: Iterable[nn.Parameter], extras: torch.Tensor) -> torch.Tensor:
        """Replace every gradient by its mean over ranks and return the mean of ``extras`` (a 1-D
        tensor of per-rank numbers), all in one flat all-reduce: on a CPU every collective costs a
        round trip between processes, so a minibatch step makes one."""
        if not self.enabled:
            return extras
        grads = [p.grad for p in parameters if p.grad is not None]
        flat = torch.cat([*(g.flatten() for g in grads), extras.to(grads[0].dtype)])
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        flat /= self.world_size
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()
        return flat[offset:].to(extras.dtype)

    def broadcast_module(self, module: nn.Module) -> None:
        """Copy rank 0's parameters and buffers to every rank."""
        if self.enabled:
            for tensor in [*module.parameters(), *module.buffers()]:
                dist.broadcast(tensor.data, src=0)

    def all_gather_object(self, obj: Any) -> list[Any]:
        """Every rank's ``obj``, in rank order (``[obj]`` with one process)."""
        if not self.enabled:
            return [obj]
        gathered: list[Any] = [None] * self.world_size
        dist.all_gather_object(gathered, obj)
        return gathered

    def shutdown(self) -> None:
        """Leave the process group (at the end of a run)."""
        if self.enabled and dist.is_initialized():
            dist.destroy_process_group()


def from_environment(device: str) -> Distributed:
    """Join the process group ``torchrun`` describes in ``WORLD_SIZE``/``RANK``/``LOCAL_RANK``.

    Without those variables this is a single process.  CUDA devices use NCCL and one GPU per local
    rank; CPU uses gloo.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1:
        return Distributed()
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    if device.startswith("cuda"):
        torch.cuda.set_device(local_rank)
    return Distributed(rank=rank, world_size=world_size, local_rank=local_rank)


def rank_device(device: str, ctx: Distributed) -> str:
    """The device this rank uses: ``cuda`` becomes ``cuda:<local_rank>`` when several ranks share a host."""
    if device.startswith("cuda") and ctx.enabled:
        return f"cuda:{ctx.local_rank}"
    return device
