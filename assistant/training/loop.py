"""The training loop RelNet and Spatial-RelNet share: seeding, the steps, logging, progress, validation, checkpoints.

A trainer prepares its data, model, optimizer and scheduler, and hands them over as a
`TrainingJob` with three callables: `draw(step)` (the step's batch indices and the RNG of its
augmentation, a function of (seed, step) only), `loss(model, indices, rng)` (the objective of one
batch and its parts for the log) and `validate(model)` (a metrics entry and a line to print).
`run_training` then starts or resumes the run in `config.out`, takes the steps, appends the mean
loss of every `log_every` steps to `train_log.jsonl`, validates and saves a checkpoint every
`checkpoint_every` steps and at the end (`run_state.save_step`), and returns where it got.

Under `torchrun` (`Processes.from_environment`; gloo on the CPU, nccl on GPUs) the same code
runs data-parallel: each process takes its share of every step's batch (`Processes.shard`:
positions rank, rank + P, ...), DistributedDataParallel averages the gradients, so a step still
learns from `config.batch` examples, and the first process alone logs, validates and writes the
checkpoints. The batch of step t is the same whatever the number of processes and a checkpoint
holds nothing per process, so a run saved by one process resumes with two and the reverse. With
more than one process each one augments its share with its own RNG (seed, step, rank), and
batch-norm statistics are taken over each share: the loss curves agree within noise, not bit
for bit (docs/training.md).
"""

from __future__ import annotations

import datetime
import json
import os
import random
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from assistant.errors import UsageError
from assistant.models.device import resolve_device
from assistant.training.run_state import rng_state, save_step, start_or_resume

PROCESS_GROUP_TIMEOUT = datetime.timedelta(hours=2)
"""How long the other processes wait for the first one's validation and checkpoint before giving up."""


def seed_everything(seed: int) -> None:
    """Python, NumPy and torch global RNGs: the model's initialisation depends on `seed` only."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def is_main_process() -> bool:
    """True outside `torchrun` and in its first process: the one that prints, logs and saves."""
    return int(os.environ.get("RANK", "0")) == 0


@dataclass(frozen=True)
class Processes:
    """The processes of one training run: this one's rank, how many there are, and its device."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def shard(self, indices: np.ndarray) -> np.ndarray:
        """This process's share of one step's batch: positions rank, rank + P, rank + 2P, ..."""
        return indices[self.rank::self.world_size]

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """The mean of each value over the processes (the values themselves with one process)."""
        if not self.distributed:
            return values
        tensor = torch.tensor(list(values.values()), dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(tensor)
        return dict(zip(values, (float(v) / self.world_size for v in tensor.tolist())))

    def barrier(self) -> None:
        if self.distributed:
            torch.distributed.barrier()

    def wrap(self, model: nn.Module) -> nn.Module:
        """The model the steps run: DistributedDataParallel around it when there are several processes."""
        if not self.distributed:
            return model
        from torch.nn.parallel import DistributedDataParallel

        device_ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(model, device_ids=device_ids, static_graph=True)


@contextmanager
def training_processes(device: str, threads: int) -> Iterator[Processes]:
    """This process's place in the run: alone, or one of `torchrun`'s (WORLD_SIZE, RANK, LOCAL_RANK).

    Under torchrun the process group is started here (nccl when the device is a GPU, each process
    on GPU LOCAL_RANK; gloo on the CPU) and ended on the way out, unless the caller started one.
    """
    torch.set_num_threads(max(1, threads))
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    resolved = resolve_device(device)
    if world_size <= 1:
        yield Processes(device=resolved)
        return
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if resolved.type == "cuda":
        if local_rank >= torch.cuda.device_count():
            raise UsageError(f"process {rank} wants GPU {local_rank}, but torch sees {torch.cuda.device_count()}; "
                             "start at most one process per GPU (torchrun --nproc-per-node)")
        resolved = torch.device("cuda", local_rank)
        torch.cuda.set_device(resolved)
    started = not torch.distributed.is_initialized()
    if started:
        torch.distributed.init_process_group("nccl" if resolved.type == "cuda" else "gloo",
                                             timeout=PROCESS_GROUP_TIMEOUT)
    try:
        yield Processes(rank, world_size, local_rank, resolved)
    finally:
        if started:
            torch.distributed.destroy_process_group()


@dataclass(frozen=True)
class CheckpointKind:
    """Which checkpoint files a trainer writes and which settings a resume must share with them."""

    format: str
    what: str
    """The network's name in messages ("RelNet")."""
    retrain: str
    """The command that makes a new run, for messages."""
    must_match: tuple[str, ...]


@dataclass
class TrainingJob:
    """What `run_training` trains: the trainer's parts (see the module docstring)."""

    name: str
    """Progress bar label, e.g. "relnet/full"."""
    config: Any
    """The run's config: out, steps, batch, seed, log_every, checkpoint_every, keep, to_json(), model_config."""
    model: nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler | None
    checkpoint: CheckpointKind
    draw: Callable[[int], tuple[np.ndarray, np.random.Generator]]
    loss: Callable[[nn.Module, np.ndarray, np.random.Generator], tuple[torch.Tensor, dict[str, float]]]
    """(model, indices, rng) -> the batch's loss and its parts; the job augments with `rng` when its config says so."""
    validate: Callable[[nn.Module], tuple[dict, str]] | None = None


@dataclass
class LoopResult:
    step: int
    seconds: float
    images_per_second: float
    last_loss: float
    checkpoint: str
    metrics: list[dict] = field(default_factory=list)


def run_training(job: TrainingJob, processes: Processes, resume: bool = False, progress: bool = True,
                 stop_at: int | None = None) -> LoopResult:
    """Start (or resume) and train until `config.steps`, or until `stop_at` with a checkpoint there.

    The schedule stays tied to `config.steps`, so a later `resume=True` continues a run stopped early.
    """
    config, out = job.config, Path(job.config.out)
    if config.batch % processes.world_size:
        raise UsageError(f"--batch {config.batch} does not split over {processes.world_size} processes; give a "
                         f"multiple of {processes.world_size}")
    out.mkdir(parents=True, exist_ok=True)
    kind = job.checkpoint
    step, metrics = start_or_resume(out, resume, config, kind.must_match, job.model, job.optimizer, job.scheduler,
                                    kind.format, kind.what, kind.retrain)
    processes.barrier()  # every process has read the run before the first one writes to it
    model = processes.wrap(job.model)
    model.train()
    log = open(out / "train_log.jsonl", "a") if processes.main else None
    bar = tqdm(total=config.steps, initial=step, desc=f"train {job.name}", unit="step",
               disable=not (progress and processes.main), dynamic_ncols=True)
    t_start = window_t = time.perf_counter()
    images = window_images = 0
    parts: list[dict[str, float]] = []
    last_loss = float("nan")
    end = config.steps if stop_at is None else min(stop_at, config.steps)
    try:
        while step < end:
            indices, rng = job.draw(step)
            if processes.distributed:
                indices, rng = processes.shard(indices), np.random.default_rng([config.seed, step, processes.rank])
            loss, part = job.loss(model, indices, rng)
            job.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            job.optimizer.step()
            if job.scheduler is not None:
                job.scheduler.step()
            step += 1
            images += config.batch
            window_images += config.batch
            last_loss = float(loss.detach())
            parts.append({"loss": last_loss, **part})
            bar.update(1)
            if step % config.log_every == 0 or step == end:
                means = processes.mean({k: float(np.mean([p[k] for p in parts])) for k in parts[0]})
                now = time.perf_counter()
                rate = window_images / max(now - window_t, 1e-9)
                entry = {"step": step, **means}
                if job.scheduler is not None:
                    entry["lr"] = job.scheduler.get_last_lr()[0]
                entry |= {"images_per_second": round(rate, 2), "time": round(now - t_start, 1)}
                if processes.distributed:
                    entry["processes"] = processes.world_size
                if log is not None:
                    log.write(json.dumps(entry) + "\n")
                    log.flush()
                bar.set_postfix(loss=f"{entry['loss']:.4f}", img_s=f"{rate:.1f}")
                parts, window_t, window_images = [], now, 0
            if step % config.checkpoint_every == 0 or step == end:
                if processes.main:
                    if job.validate is not None:
                        entry, line = job.validate(job.model)
                        metrics.append({"step": step, **entry})
                        with open(out / "metrics.jsonl", "a") as f:
                            f.write(json.dumps(metrics[-1]) + "\n")
                        bar.write(f"step {step}: {line}", file=sys.stderr)
                    _save(job, out, step, metrics)
                processes.barrier()
    finally:
        bar.close()
        if log is not None:
            log.close()
    seconds = time.perf_counter() - t_start
    return LoopResult(step=step, seconds=seconds, images_per_second=images / max(seconds, 1e-9), last_loss=last_loss,
                      checkpoint=str(out / "last.pt"), metrics=metrics)


def _save(job: TrainingJob, out: Path, step: int, metrics: list[dict]) -> None:
    """The checkpoint of `step` (format in `assistant.models.checkpoint`): the same keys whatever the processes."""
    payload = {"config": job.config.model_config.to_json(), "model": job.model.state_dict(), "step": step,
               "train": job.config.to_json(), "optimizer": job.optimizer.state_dict()}
    if job.scheduler is not None:
        payload["scheduler"] = job.scheduler.state_dict()
    payload |= {"rng": rng_state(), "metrics": metrics}
    save_step(out, step, payload, job.checkpoint.format, job.config.keep)
