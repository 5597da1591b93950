"""Data-parallel training under torchrun: the rank, world size and device from its environment variables,
the model wrapped in DistributedDataParallel, and a check that the ranks' weights agree; a no-op in a
single process."""

from __future__ import annotations

import os

import torch
from torch import nn

from keytween.errors import InputError


class Distributed:
    """torchrun's environment → rank, world size and device; a no-op in a single process."""

    def __init__(self, device: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise InputError("--device cuda was asked for, but torch sees no CUDA device")
        if device == "cuda" and self.world > 1:
            device = f"cuda:{local_rank}"
        self.device = torch.device(device)
        if self.world > 1:
            import torch.distributed as dist

            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        """Whether this is rank 0, the process that logs and saves."""
        return self.rank == 0

    def wrap(self, model: nn.Module) -> nn.Module:
        """The model as DistributedDataParallel across the ranks (itself in a single process)."""
        if self.world == 1:
            return model
        from torch.nn.parallel import DistributedDataParallel

        return DistributedDataParallel(model, device_ids=[self.device.index] if self.device.type == "cuda" else None)

    def checksums(self, model: nn.Module) -> list[float]:
        """One number per rank summarising its weights (all equal when DDP kept them in sync)."""
        local = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum().reshape(1)
        if self.world == 1:
            return [float(local)]
        import torch.distributed as dist

        gathered = [torch.zeros_like(local) for _ in range(self.world)]
        dist.all_gather(gathered, local.to(self.device) if self.device.type == "cuda" else local)
        return [float(g) for g in gathered]

    def close(self) -> None:
        """Leave the process group (after every rank reaches the barrier)."""
        if self.world > 1:
            import torch.distributed as dist

            # Every rank reaches the barrier before any tears the group down: destroying it while a peer
            # is still in a collective (or writing its last checkpoint) can hang gloo's teardown.
            dist.barrier()
            dist.destroy_process_group()
