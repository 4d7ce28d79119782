"""Spatial-RelNet weight files: the shipped default and any trained checkpoint, one loader.

The package ships one trained Spatial-RelNet (`SHIPPED_WEIGHTS`, float16, a few MB; its model card
is `weights/MODEL_CARD.md`), which `assistant run` uses by default. Training checkpoints and
weights-only exports share the format "assistant-spatial-relnet-checkpoint/1" (config, model,
step, train settings, metrics; training files add optimizer and RNG state). Every expected
failure (missing file, foreign file, other format version, weights that do not fit the config)
is a `UsageError` naming the command that makes a new file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


from assistant.errors import UsageError
from assistant.models.checkpoint import export_weights, read_checkpoint
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig

SPATIAL_CHECKPOINT_FORMAT = "assistant-spatial-relnet-checkpoint/1"
SPATIAL_RETRAIN = ("assistant train spatial --data DIR --cache DIR --out DIR, then "
                   "assistant export spatial --checkpoint DIR/last.pt")
SHIPPED_WEIGHTS = Path(__file__).parent / "weights" / "spatial_relnet.pt"


def load_spatial_relnet(path: Path | None = None) -> tuple[SpatialRelNet, dict[str, Any]]:
    """Eval-mode float32 Spatial-RelNet from `path` (default: the shipped weights) and its metadata."""
    path = Path(path) if path is not None else SHIPPED_WEIGHTS
    data = read_checkpoint(path, SPATIAL_CHECKPOINT_FORMAT, "Spatial-RelNet", SPATIAL_RETRAIN)
    try:
        config = SpatialRelNetConfig.from_json(data["config"])
    except (TypeError, ValueError, KeyError) as error:
        raise UsageError(f"{path}: bad Spatial-RelNet config ({error})") from None
    model = SpatialRelNet(config)
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in data["model"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise UsageError(f"{path}: the weights do not fit a Spatial-RelNet of config {config.to_json()} ({first})") from None
    model.eval()
    meta = {k: v for k, v in data.items() if k not in ("model", "optimizer", "rng")}
    meta["path"] = str(path)
    return model, meta


def export_spatial(checkpoint: Path, out: Path = SHIPPED_WEIGHTS, half: bool = True,
                   extra: dict[str, Any] | None = None) -> Path:
    """A weights-only (by default float16) file from a training checkpoint."""
    export_weights(checkpoint, out, half=half, fmt=SPATIAL_CHECKPOINT_FORMAT, what="Spatial-RelNet",
                   retrain=SPATIAL_RETRAIN, extra=extra)
    return Path(out)
