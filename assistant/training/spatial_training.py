"""The Spatial-RelNet training loop: no pixel labels, only the frozen teacher's cached verdicts.

Optimisation as in the paper: Adam, learning rate 1e-3 (constant), random initialisation (or, with
`init`, the weights of an earlier Spatial-RelNet, e.g. to carry a trained one over to another
teacher or another training set without paying its whole budget again; the optimizer starts
fresh). With `backbone="fast_scnn_lite0"` the ImageNet stream starts from the Lite0 weights and
learns at `pretrained_lr_scale` x `lr`; a fast_scnn `init` is widened to it (its maps unchanged).
Each step draws `batch` examples uniformly (the draw and the augmentation of step t depend only
on (seed, t), as in RelNet's loop), predicts the six maps and takes the loss of `loss`:
- "sampled" (the paper): `spatial_loss.sampled_loss`, 20 pixels sampled per map, plus
  `sobel_weight` x `sobel_penalty`;
- "dense" (the ablation): `spatial_loss.dense_loss` over every pixel, plus the same Sobel term.
The teacher is whatever the cache holds: implanted features (the paper's method) or pasted pixels
(the paste baseline), so all three trainings share this loop and its budget.

The steps, the log, validation and checkpoints are the shared loop's (`assistant.training.loop`,
which also runs the training data-parallel under `torchrun`); the configuration and its checks
are `assistant.training.configs.SpatialTrainConfig`.
Checkpoints (format "assistant-spatial-relnet-checkpoint/1": config, model, step, train, optimizer,
rng, metrics) go to `out/step_NNNNNN.pt` every `checkpoint_every` steps and at the end, `last.pt`
is the newest, `resume=True` continues exactly. With a validation cache, every checkpoint records
the dense squared error against the validation teacher fields and the sampled loss there (fixed
sampling seed) in `out/metrics.jsonl`; the loss every `log_every` steps goes to `train_log.jsonl`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from assistant.dataset.format import Dataset
from assistant.errors import UsageError
from assistant.models.device import model_device
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig, widen_state_dict
from assistant.models.spatial_weights import SPATIAL_CHECKPOINT_FORMAT, SPATIAL_RETRAIN, load_spatial_relnet
from assistant.training.configs import LOSSES, SPATIAL_RESUME_MUST_MATCH, SpatialTrainConfig
from assistant.training.loop import (CheckpointKind, LoopResult, TrainingJob, run_training, seed_everything,
                                     training_processes)
from assistant.training.spatial_examples import SpatialExamples
from assistant.training.spatial_loss import dense_loss, sampled_loss, sobel_penalty, teacher_targets
from assistant.training.teacher_cache import TeacherCache

__all__ = ["LOSSES", "SpatialTrainConfig", "SpatialTrainResult", "step_loss", "train_spatial", "validate"]

RESUME_MUST_MATCH = SPATIAL_RESUME_MUST_MATCH
CHECKPOINTS = CheckpointKind(SPATIAL_CHECKPOINT_FORMAT, "Spatial-RelNet", SPATIAL_RETRAIN, SPATIAL_RESUME_MUST_MATCH)


@dataclass
class SpatialTrainResult(LoopResult):
    """The loop's result plus the number of training examples (cached teacher fields) it drew from."""

    examples: int = 0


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
    with training_processes(config.device, config.threads) as processes:
        model_config = config.model_config
        init = _read_init(Path(config.init), model_config) if config.init else None  # refuse a bad file first
        if examples is None:
            examples = load_examples(config.data, config.cache, model_config, config.max_examples)
        if val_examples is None and config.val and config.val_cache:
            val_examples = load_examples(config.val, config.val_cache, model_config)

        seed_everything(config.seed)
        model = SpatialRelNet(model_config)
        if model_config.imagenet_width:
            model.load_imagenet()  # a fast_scnn init keeps these: `widen_state_dict`
        if init is not None:
            model.load_state_dict(init if init.keys() == model.state_dict().keys() else widen_state_dict(init, model))
        device = processes.device
        model.to(device)
        pretrained, new = model.parameter_groups()
        groups = [{"params": new, "lr": config.lr}]
        if pretrained:
            groups.append({"params": pretrained, "lr": config.lr * config.pretrained_lr_scale})
        optimizer = torch.optim.Adam(groups, lr=config.lr)

        def draw(step: int) -> tuple[np.ndarray, np.random.Generator]:
            rng = np.random.default_rng([config.seed, step])
            return rng.integers(0, len(examples), size=config.batch), rng

        def batch_loss(net, indices: np.ndarray, rng: np.random.Generator):
            x, fields = examples.batch(indices, rng if config.augment else None)
            generator = torch.Generator(device=device).manual_seed(int(rng.integers(2**62)))
            return step_loss(net, x.to(device), fields.to(device), config, generator)

        def validation(net) -> tuple[dict, str]:
            entry = validate(net, val_examples, config, config.val_limit)
            return entry, f"val dense mse {entry['val_dense_mse']:.4f}, sampled {entry['val_sampled_loss']:.4f}"

        job = TrainingJob(f"spatial/{config.loss}", config, model, optimizer, None, CHECKPOINTS, draw=draw,
                          loss=batch_loss, validate=validation if val_examples is not None else None)
        result = run_training(job, processes, resume, progress, stop_at)
    return SpatialTrainResult(**vars(result), examples=len(examples))


def _read_init(path: Path, model_config: SpatialRelNetConfig) -> dict[str, torch.Tensor]:
    """The state dict of another Spatial-RelNet (training checkpoint or export) of the shape this run builds."""
    try:
        source, _ = load_spatial_relnet(path)
    except UsageError as error:
        raise UsageError(f"--init: {error}") from None
    if source.config != model_config and not _widens(source.config, model_config):
        raise UsageError(f"--init {path}: a Spatial-RelNet of config {source.config.to_json()}, but this run builds "
                         f"{model_config.to_json()}; start from a network of the same shape or from scratch")
    return source.state_dict()


def _widens(source: SpatialRelNetConfig, target: SpatialRelNetConfig) -> bool:
    """Whether `target` is `source` with the ImageNet stream added (`widen_state_dict` carries it over)."""
    return source.backbone == "fast_scnn" and target.backbone != "fast_scnn" and \
        replace(source, backbone=target.backbone) == target
