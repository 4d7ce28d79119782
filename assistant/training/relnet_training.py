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

Checkpoints (format in `assistant.models.checkpoint`) go to `out/step_NNNNNN.pt` every
`checkpoint_every` steps and at the end, `out/last.pt` always points at the newest one; only the
newest `keep` step files are kept. Each checkpoint is evaluated on `val` (when given) and the
result appended to `out/metrics.jsonl`; `out/train_log.jsonl` holds the loss, learning rate and
images/s every `log_every` steps.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from assistant.dataset.format import Dataset
from assistant.errors import UsageError
from assistant.models.checkpoint import CHECKPOINT_FORMAT, RELNET_RETRAIN, safe_load
from assistant.models.device import resolve_device
from assistant.models.efficientnet_lite import ImageNetWeightsMissing
from assistant.models.relnet import PRETRAINED_RELNETS, RelNetConfig, build_relnet, load_torchvision_init
from assistant.models.variants import OPTIMIZERS
from assistant.training.pairs import BalancedSampler, PairDataset
from assistant.training.relnet_eval import evaluate
from assistant.training.run_state import rng_state, save_step, start_or_resume


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    val: str | None = None
    variant: str = "full"
    width: int = 128
    height: int = 96
    base_width: int = 64
    steps: int = 20000
    batch: int = 32
    lr: float = 1e-3
    momentum: float = 0.9
    weight_decay: float = 1e-4
    warmup: int = 200
    checkpoint_every: int = 500
    log_every: int = 25
    keep: int = 3
    seed: int = 0
    threads: int = 2
    augment: bool = True
    init: str | None = None
    none_class: bool = False
    graded: bool = False
    """Sigmoid outputs trained to the oracle's clarity per relation (`models/relnet.py`)."""
    channel_shuffle: float = 0.0
    """Probability of permuting the RGB channels of a training example (`pairs.py`)."""
    object_recolour: float = 0.0
    """Probability of recolouring every segment of a training example on its own (`pairs.py`)."""
    val_limit: int | None = None
    max_images: int | None = None
    """Use only the first N images of `data` (smoke runs and tests)."""
    backbone: str = "resnet18"
    """"resnet18" from random weights, or "efficientnet_lite0" from ImageNet (`models/relnet.py`)."""
    optimizer: str = "sgd"
    """"sgd" (momentum `momentum`) or "adamw" (decoupled weight decay `weight_decay`)."""
    pretrained_lr_scale: float = 1.0
    """Learning rate of the ImageNet-initialised parameters as a fraction of `lr` (new layers get `lr`)."""
    device: str = "cpu"
    """`--device auto|cpu|cuda` (`models/device.py`); not part of the run's identity, so a resume may move."""

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise UsageError(f"unknown optimizer {self.optimizer!r}: choose one of {', '.join(OPTIMIZERS)}")
        if not 0 < self.pretrained_lr_scale <= 10:
            raise UsageError(f"pretrained learning-rate scale {self.pretrained_lr_scale} must lie in (0, 10]")

    @property
    def model_config(self) -> RelNetConfig:
        return RelNetConfig(variant=self.variant, width=self.width, height=self.height, base_width=self.base_width,
                            none_class=self.none_class, graded=self.graded, backbone=self.backbone)

    def to_json(self) -> dict:
        return asdict(self)


RESUME_MUST_MATCH = ("variant", "width", "height", "base_width", "none_class", "graded", "batch", "seed", "augment",
                     "channel_shuffle", "object_recolour", "data", "backbone", "optimizer", "pretrained_lr_scale")


@dataclass
class TrainResult:
    step: int
    seconds: float
    images_per_second: float
    last_loss: float
    checkpoint: str
    metrics: list[dict] = field(default_factory=list)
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
    six-way one re-learns only the head's last layer from scratch.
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
    torch.set_num_threads(max(1, config.threads))
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    model_config = config.model_config
    if pairs is None:
        pairs = PairDataset(Dataset(Path(config.data)), model_config, max_images=config.max_images,
                            segmentation=config.object_recolour > 0)
    if val_pairs is None and config.val:
        val_pairs = PairDataset(Dataset(Path(config.val)), model_config)
    sampler = BalancedSampler(pairs.labels, config.seed, pairs.num_label_classes)

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    model = build_relnet(model_config)
    if config.init:
        try:
            load_torchvision_init(model, init_state(Path(config.init)))
        except ValueError as error:
            raise UsageError(f"--init {config.init}: {error}") from None
    elif isinstance(model, PRETRAINED_RELNETS):
        try:
            model.load_imagenet()
        except ImageNetWeightsMissing as error:
            raise UsageError(str(error)) from None
    device = resolve_device(config.device)
    model.to(device)  # before the optimizer, whose state then lives on the device too
    optimizer = make_optimizer(model, config)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, config.warmup, config.steps))
    step, metrics = start_or_resume(out, resume, config, RESUME_MUST_MATCH, model, optimizer, scheduler,
                                    CHECKPOINT_FORMAT, "RelNet", RELNET_RETRAIN)

    # Six-way / none-class: cross-entropy on the label. Graded: binary cross-entropy of each
    # relation's sigmoid against its clarity (a soft target in [0, 1]).
    criterion = nn.BCEWithLogitsLoss() if model_config.graded else nn.CrossEntropyLoss()
    model.train()
    log = open(out / "train_log.jsonl", "a")
    t_start, images, losses, window_t, window_images = time.perf_counter(), 0, [], time.perf_counter(), 0
    last_loss = float("nan")
    bar = tqdm(total=config.steps, initial=step, desc=f"train relnet/{config.variant}", unit="step",
               disable=not progress, dynamic_ncols=True)
    try:
        end = config.steps if stop_at is None else min(stop_at, config.steps)
        while step < end:
            indices, rng = sampler.indices(step, config.batch)
            x, y, clarity = pairs.batch_with_clarity(indices, rng if config.augment else None, config.channel_shuffle,
                                                     config.object_recolour)
            target = clarity if model_config.graded else y
            loss = criterion(model(x.to(device)), target.to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            step += 1
            images += len(y)
            window_images += len(y)
            last_loss = float(loss.detach())
            losses.append(last_loss)
            bar.update(1)
            if step % config.log_every == 0 or step == end:
                now = time.perf_counter()
                rate = window_images / max(now - window_t, 1e-9)
                entry = {"step": step, "loss": float(np.mean(losses)), "lr": scheduler.get_last_lr()[0],
                         "images_per_second": round(rate, 2), "time": round(now - t_start, 1)}
                log.write(json.dumps(entry) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{entry['loss']:.3f}", img_s=f"{rate:.1f}")
                losses, window_t, window_images = [], now, 0
            if step % config.checkpoint_every == 0 or step == end:
                if val_pairs is not None:
                    s = evaluate(model, val_pairs, limit=config.val_limit)
                    metrics.append({"step": step, "split": str(config.val), **s.to_json()})
                    with open(out / "metrics.jsonl", "a") as f:
                        f.write(json.dumps(metrics[-1]) + "\n")
                    bar.write(f"step {step}: val mean accuracy {100 * s.mean:.1f} % "
                              + " ".join(f"{k} {100 * v:.0f}" for k, v in s.per_relation.items() if v is not None)
                              + (f" (no relation {100 * s.none:.0f})" if s.none is not None else ""),
                              file=sys.stderr)
                _save(out, step, model, optimizer, scheduler, config, metrics)
    finally:
        bar.close()
        log.close()
    seconds = time.perf_counter() - t_start
    return TrainResult(step=step, seconds=seconds, images_per_second=images / max(seconds, 1e-9), last_loss=last_loss,
                       checkpoint=str(out / "last.pt"), metrics=metrics, class_counts=pairs.class_counts())


def _save(out: Path, step: int, model, optimizer, scheduler, config: TrainConfig, metrics: list[dict]) -> None:
    save_step(out, step, {"config": config.model_config.to_json(), "model": model.state_dict(), "step": step,
                          "train": config.to_json(), "optimizer": optimizer.state_dict(),
                          "scheduler": scheduler.state_dict(), "rng": rng_state(), "metrics": metrics},
              CHECKPOINT_FORMAT, config.keep)
