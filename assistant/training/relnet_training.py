"""The RelNet training loop: cross-entropy, SGD, class-balanced batches, resumable checkpoints.

Optimisation (the paper: "SGD with a learning rate of 1e-3", from ImageNet weights):
- SGD, momentum 0.9, weight decay 1e-4, base learning rate `lr` (default 1e-3, the paper's);
- schedule: linear warm-up over `warmup` steps, then cosine decay to 0 at `steps`.
  The paper fine-tunes a pretrained network. Here random initialisation is the default backbone
  (`resnet18`), and from scratch 1e-3 is slow, so a run may set a larger `lr`; the backbones with
  an ImageNet part (`resnet18_lite0`, `efficientnet_lite0`) start it from the registry package's
  weights, and `pretrained_lr_scale` keeps those layers at a fraction of `lr`. AdamW
  (`optimizer="adamw"`) is the alternative to SGD.
- batches of `batch` examples drawn by `BalancedSampler` with the augmentation of `pairs.py`
  (`channel_shuffle`: its optional RGB permutation).

Determinism: the batch and the augmentation of step t depend only on (seed, t), the model is
initialised from `seed`, and a checkpoint stores model, optimizer, scheduler, step and all RNG
states, so `resume=True` continues exactly as an uninterrupted run would (same thread count).

The steps, the log, validation and checkpoints are the shared loop's (`assistant.training.loop`,
which also runs the training data-parallel under `torchrun`). Checkpoints (format in
`assistant.models.checkpoint`) go to `out/step_NNNNNN.pt` every `checkpoint_every` steps and at
the end, `out/last.pt` always points at the newest one; only the newest `keep` step files are
kept. Each checkpoint is evaluated on `val` (when given) and the result appended to
`out/metrics.jsonl`; `out/train_log.jsonl` holds the loss, learning rate and images/s every
`log_every` steps. The configuration (`TrainConfig`) and its checks are in
`assistant.training.configs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from assistant.dataset.format import Dataset
from assistant.errors import UsageError
from assistant.models.checkpoint import CHECKPOINT_FORMAT, RELNET_RETRAIN, safe_load
from assistant.models.efficientnet_lite import ImageNetWeightsMissing
from assistant.models.relnet import PRETRAINED_RELNETS, build_relnet, load_torchvision_init
from assistant.training.configs import RELNET_RESUME_MUST_MATCH, TrainConfig
from assistant.training.loop import (CheckpointKind, LoopResult, TrainingJob, run_training, seed_everything,
                                     training_processes)
from assistant.training.pairs import BalancedSampler, PairDataset
from assistant.training.relnet_eval import evaluate

__all__ = ["TrainConfig", "TrainResult", "init_state", "lr_factor", "make_optimizer", "train_relnet"]

RESUME_MUST_MATCH = RELNET_RESUME_MUST_MATCH
CHECKPOINTS = CheckpointKind(CHECKPOINT_FORMAT, "RelNet", RELNET_RETRAIN, RELNET_RESUME_MUST_MATCH)


@dataclass
class TrainResult(LoopResult):
    """The loop's result plus how many training pairs each relation had."""

    class_counts: dict[str, int] = field(default_factory=dict)


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up then cosine decay to 0 (multiplier of the base lr at optimizer step `step`)."""
    if warmup and step < warmup:
        return (step + 1) / warmup
    span = max(total - warmup, 1)
    return 0.5 * (1.0 + math.cos(math.pi * min(step - warmup, span) / span))


def init_state(path: Path) -> dict[str, torch.Tensor]:
    """The state dict `--init` starts from: a torchvision resnet18 file, or one of our RelNet checkpoints.

    Either way fc is not loaded (`load_torchvision_init`): starting a none-class RelNet from a
    six-way one re-learns only the head's last layer from scratch, and so does a six-way RelNet
    continued on a new schedule from its own exported weights.
    """
    try:
        data = safe_load(path)
    except Exception as error:  # torch raises many types for a missing, corrupt or foreign file
        raise UsageError(f"--init {path}: not readable ({type(error).__name__}: {error})") from None
    if isinstance(data, dict) and data.get("format") == CHECKPOINT_FORMAT:
        data = data.get("model", {})
    if not isinstance(data, dict) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise UsageError(f"--init {path}: neither a torchvision resnet18 state dict nor a RelNet checkpoint")
    return data


def make_optimizer(model: nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    """SGD or AdamW; an ImageNet backbone's parameters learn at `pretrained_lr_scale * lr`.

    Batch-norm and bias parameters get weight decay like the rest (as the paper's SGD does);
    the scheduler multiplies each group's own rate, so the ratio holds over the whole schedule.
    """
    if isinstance(model, PRETRAINED_RELNETS):
        pretrained, new = model.parameter_groups()
        groups = [{"params": pretrained, "lr": config.lr * config.pretrained_lr_scale}, {"params": new, "lr": config.lr}]
    else:
        groups = [{"params": list(model.parameters()), "lr": config.lr}]
    if config.optimizer == "adamw":
        return torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.SGD(groups, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)


def train_relnet(config: TrainConfig, resume: bool = False, progress: bool = True,
                 pairs: PairDataset | None = None, val_pairs: PairDataset | None = None,
                 stop_at: int | None = None) -> TrainResult:
    """Train (or continue training) a RelNet; returns where it got.

    `stop_at` ends this invocation after that step (with a checkpoint) without changing the
    schedule, which stays tied to `config.steps`: a later `resume=True` run continues it.
    `pairs` / `val_pairs` may be passed in (tests, or to share one preloaded dataset).
    """
    with training_processes(config.device, config.threads) as processes:
        model_config = config.model_config
        if pairs is None:
            pairs = PairDataset(Dataset(Path(config.data)), model_config, max_images=config.max_images,
                                segmentation=config.object_recolour > 0)
        if val_pairs is None and config.val:
            val_pairs = PairDataset(Dataset(Path(config.val)), model_config)
        sampler = BalancedSampler(pairs.labels, config.seed, pairs.num_label_classes)

        seed_everything(config.seed)
        model = build_relnet(model_config)
        if isinstance(model, PRETRAINED_RELNETS):  # ImageNet first; an --init then loads over it
            try:
                model.load_imagenet()
            except ImageNetWeightsMissing as error:
                raise UsageError(str(error)) from None
        if config.init:
            try:
                load_torchvision_init(model, init_state(Path(config.init)))
            except ValueError as error:
                raise UsageError(f"--init {config.init}: {error}") from None
        device = processes.device
        model.to(device)  # before the optimizer, whose state then lives on the device too
        optimizer = make_optimizer(model, config)
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, config.warmup, config.steps))
        # Six-way / none-class: cross-entropy on the label. Graded: binary cross-entropy of each
        # relation's sigmoid against its clarity (a soft target in [0, 1]).
        criterion = nn.BCEWithLogitsLoss() if model_config.graded else nn.CrossEntropyLoss()

        def batch_loss(net: nn.Module, indices: np.ndarray, rng: np.random.Generator):
            x, y, clarity = pairs.batch_with_clarity(indices, rng if config.augment else None,
                                                     config.channel_shuffle, config.object_recolour)
            target = clarity if model_config.graded else y
            return criterion(net(x.to(device)), target.to(device)), {}

        def validate(net: nn.Module) -> tuple[dict, str]:
            s = evaluate(net, val_pairs, limit=config.val_limit)
            line = (f"val mean accuracy {100 * s.mean:.1f} % "
                    + " ".join(f"{k} {100 * v:.0f}" for k, v in s.per_relation.items() if v is not None)
                    + (f" (no relation {100 * s.none:.0f})" if s.none is not None else ""))
            return {"split": str(config.val), **s.to_json()}, line

        job = TrainingJob(f"relnet/{config.variant}", config, model, optimizer, scheduler, CHECKPOINTS,
                          draw=lambda step: sampler.indices(step, config.batch), loss=batch_loss,
                          validate=validate if val_pairs is not None else None)
        result = run_training(job, processes, resume, progress, stop_at)
    return TrainResult(**vars(result), class_counts=pairs.class_counts())
