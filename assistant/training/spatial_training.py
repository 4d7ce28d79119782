"""The Spatial-RelNet training loop: no pixel labels, only the frozen teacher's cached verdicts.

Optimisation as in the paper: Adam, learning rate 1e-3 (constant), random initialisation (or, with
`init`, the weights of an earlier Spatial-RelNet, e.g. to carry a trained one over to another
teacher or another training set without paying its whole budget again; the optimizer starts
fresh). Each step draws `batch` examples uniformly (the draw and the augmentation of step t
depend only on (seed, t), as in RelNet's loop), predicts the six maps and takes the loss of `loss`:
- "sampled" (the paper): `spatial_loss.sampled_loss`, 20 pixels sampled per map, plus
  `sobel_weight` x `sobel_penalty`;
- "dense" (the ablation): `spatial_loss.dense_loss` over every pixel, plus the same Sobel term.
The teacher is whatever the cache holds: implanted features (the paper's method) or pasted pixels
(the paste baseline), so all three trainings share this loop and its budget.

Checkpoints (format "assistant-spatial-relnet-checkpoint/1": config, model, step, train, optimizer,
rng, metrics) go to `out/step_NNNNNN.pt` every `checkpoint_every` steps and at the end, `last.pt`
is the newest, `resume=True` continues exactly. With a validation cache, every checkpoint records
the dense squared error against the validation teacher fields and the sampled loss there (fixed
sampling seed) in `out/metrics.jsonl`; the loss every `log_every` steps goes to `train_log.jsonl`.
"""

from __future__ import annotations

import json
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from assistant.dataset.format import Dataset
from assistant.errors import UsageError
from assistant.models.device import model_device, resolve_device
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig
from assistant.models.spatial_weights import SPATIAL_CHECKPOINT_FORMAT, SPATIAL_RETRAIN, load_spatial_relnet
from assistant.training.spatial_examples import SpatialExamples
from assistant.training.spatial_loss import dense_loss, sampled_loss, sobel_penalty, teacher_targets
from assistant.training.run_state import rng_state, save_step, start_or_resume
from assistant.training.teacher_cache import TeacherCache

LOSSES = ("sampled", "dense")
RESUME_MUST_MATCH = ("data", "cache", "loss", "width", "height", "width_multiplier", "batch", "seed",
                     "samples_per_map", "sobel_weight", "uniform_mix", "augment", "init")


@dataclass(frozen=True)
class SpatialTrainConfig:
    data: str
    cache: str
    out: str
    val: str | None = None
    val_cache: str | None = None
    loss: str = "sampled"
    width: int = 128
    height: int = 96
    width_multiplier: float = 1.0
    steps: int = 3000
    batch: int = 16
    lr: float = 1e-3
    samples_per_map: int = 20
    sobel_weight: float = 0.01
    uniform_mix: float = 0.0
    checkpoint_every: int = 250
    log_every: int = 25
    keep: int = 3
    seed: int = 0
    threads: int = 2
    device: str = "cpu"
    """`--device auto|cpu|cuda` (`models/device.py`); not part of the run's identity, so a resume may move."""
    augment: bool = True
    max_examples: int | None = None
    val_limit: int | None = 200
    init: str | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise UsageError(f"--loss {self.loss}: use one of {', '.join(LOSSES)}")
        for name in ("steps", "batch", "samples_per_map", "checkpoint_every", "log_every"):
            if getattr(self, name) <= 0:
                raise UsageError(f"--{name.replace('_', '-')} must be positive (got {getattr(self, name)})")
        if not 0.0 <= self.uniform_mix <= 1.0:
            raise UsageError(f"--uniform-mix {self.uniform_mix}: must lie in [0, 1]")

    @property
    def model_config(self) -> SpatialRelNetConfig:
        return SpatialRelNetConfig(width=self.width, height=self.height, width_multiplier=self.width_multiplier)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class SpatialTrainResult:
    step: int
    seconds: float
    images_per_second: float
    last_loss: float
    checkpoint: str
    examples: int
    metrics: list[dict] = field(default_factory=list)


def step_loss(model: SpatialRelNet, x: torch.Tensor, fields: torch.Tensor, config: SpatialTrainConfig,
              generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """The training objective of one batch and its parts (for logging)."""
    maps = model(x)
    targets = teacher_targets(fields, maps.shape[-2], maps.shape[-1])
    if config.loss == "dense":
        fit = dense_loss(maps, targets)
    else:
        fit = sampled_loss(maps, targets, config.samples_per_map, generator, config.uniform_mix)
    smooth = sobel_penalty(maps)
    return fit + config.sobel_weight * smooth, {"fit": float(fit.detach()), "sobel": float(smooth.detach())}


def validate(model: SpatialRelNet, examples: SpatialExamples, config: SpatialTrainConfig, limit: int | None = None,
             batch: int = 32) -> dict[str, float]:
    """Dense squared error against the teacher fields and the paper's sampled loss (seed 0)."""
    was_training = model.training
    model.eval()
    n = len(examples) if limit is None else min(limit, len(examples))
    device = model_device(model)
    generator = torch.Generator(device=device).manual_seed(0)
    dense = sampled = 0.0
    with torch.inference_mode():
        for start in range(0, n, batch):
            x, fields = examples.batch(range(start, min(start + batch, n)))
            x, fields = x.to(device), fields.to(device)
            maps = model(x)
            targets = teacher_targets(fields, maps.shape[-2], maps.shape[-1])
            dense += float(dense_loss(maps, targets)) * len(x)
            sampled += float(sampled_loss(maps, targets, config.samples_per_map, generator)) * len(x)
    model.train(was_training)
    return {"val_dense_mse": dense / n, "val_sampled_loss": sampled / n, "val_examples": n}


def load_examples(data: str, cache: str, config: SpatialRelNetConfig, limit: int | None = None) -> SpatialExamples:
    return SpatialExamples(Dataset(Path(data)), TeacherCache(Path(cache)), config, max_examples=limit)


def train_spatial(config: SpatialTrainConfig, resume: bool = False, progress: bool = True,
                  examples: SpatialExamples | None = None, val_examples: SpatialExamples | None = None,
                  stop_at: int | None = None) -> SpatialTrainResult:
    """Train (or continue) a Spatial-RelNet from a teacher cache; returns where it got."""
    torch.set_num_threads(max(1, config.threads))
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    model_config = config.model_config
    init = _read_init(Path(config.init), model_config) if config.init else None  # refuse a bad file before loading data
    if examples is None:
        examples = load_examples(config.data, config.cache, model_config, config.max_examples)
    if val_examples is None and config.val and config.val_cache:
        val_examples = load_examples(config.val, config.val_cache, model_config)

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    model = SpatialRelNet(model_config)
    if init is not None:
        model.load_state_dict(init)
    device = resolve_device(config.device)
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    step, metrics = start_or_resume(out, resume, config, RESUME_MUST_MATCH, model, optimizer, None,
                                    SPATIAL_CHECKPOINT_FORMAT, "Spatial-RelNet", SPATIAL_RETRAIN)

    model.train()
    log = open(out / "train_log.jsonl", "a")
    t_start, images, window_t, window_images = time.perf_counter(), 0, time.perf_counter(), 0
    parts: list[dict[str, float]] = []
    last_loss = float("nan")
    bar = tqdm(total=config.steps, initial=step, desc=f"train spatial/{config.loss}", unit="step",
               disable=not progress, dynamic_ncols=True)
    try:
        end = config.steps if stop_at is None else min(stop_at, config.steps)
        while step < end:
            rng = np.random.default_rng([config.seed, step])
            indices = rng.integers(0, len(examples), size=config.batch)
            x, fields = examples.batch(indices, rng if config.augment else None)
            generator = torch.Generator(device=device).manual_seed(int(rng.integers(2**62)))
            loss, part = step_loss(model, x.to(device), fields.to(device), config, generator)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            images += len(x)
            window_images += len(x)
            last_loss = float(loss.detach())
            parts.append({"loss": last_loss, **part})
            bar.update(1)
            if step % config.log_every == 0 or step == end:
                now = time.perf_counter()
                rate = window_images / max(now - window_t, 1e-9)
                entry = {"step": step, **{k: float(np.mean([p[k] for p in parts])) for k in parts[0]},
                         "images_per_second": round(rate, 2), "time": round(now - t_start, 1)}
                log.write(json.dumps(entry) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{entry['loss']:.4f}", img_s=f"{rate:.1f}")
                parts, window_t, window_images = [], now, 0
            if step % config.checkpoint_every == 0 or step == end:
                if val_examples is not None:
                    metrics.append({"step": step, **validate(model, val_examples, config, config.val_limit)})
                    with open(out / "metrics.jsonl", "a") as f:
                        f.write(json.dumps(metrics[-1]) + "\n")
                    bar.write(f"step {step}: val dense mse {metrics[-1]['val_dense_mse']:.4f}, "
                              f"sampled {metrics[-1]['val_sampled_loss']:.4f}", file=sys.stderr)
                _save(out, step, model, optimizer, config, metrics)
    finally:
        bar.close()
        log.close()
    seconds = time.perf_counter() - t_start
    return SpatialTrainResult(step=step, seconds=seconds, images_per_second=images / max(seconds, 1e-9),
                              last_loss=last_loss, checkpoint=str(out / "last.pt"), examples=len(examples), metrics=metrics)


def _read_init(path: Path, model_config: SpatialRelNetConfig) -> dict[str, torch.Tensor]:
    """The state dict of another Spatial-RelNet (training checkpoint or export) of the shape this run builds."""
    try:
        source, _ = load_spatial_relnet(path)
    except UsageError as error:
        raise UsageError(f"--init: {error}") from None
    if source.config != model_config:
        raise UsageError(f"--init {path}: a Spatial-RelNet of config {source.config.to_json()}, but this run builds "
                         f"{model_config.to_json()}; start from a network of the same shape or from scratch")
    return source.state_dict()


def _save(out: Path, step: int, model, optimizer, config: SpatialTrainConfig, metrics: list[dict]) -> None:
    save_step(out, step, {"config": config.model_config.to_json(), "model": model.state_dict(), "step": step,
                          "train": config.to_json(), "optimizer": optimizer.state_dict(), "rng": rng_state(),
                          "metrics": metrics}, SPATIAL_CHECKPOINT_FORMAT, config.keep)
