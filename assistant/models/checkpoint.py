"""RelNet checkpoint files: one versioned format for training state and for frozen weights.

A checkpoint is a `torch.save`d dict (format "assistant-relnet-checkpoint/1"):

    format       "assistant-relnet-checkpoint/1"
    config       RelNetConfig.to_json() (variant, input width/height, base width)
    model        the state dict
    step         optimizer steps taken
    train        the TrainConfig as JSON (absent in weights-only files)
    optimizer    SGD state dict                      (training checkpoints only)
    scheduler    LR scheduler state dict             (training checkpoints only)
    rng          torch / numpy / python RNG states   (training checkpoints only)
    metrics      list of validation results so far

`load_relnet` reads either kind and returns an eval-mode model; every expected failure (missing
file, not a checkpoint, other format version, weights that do not fit) is a `UsageError` whose
message says what to do.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from assistant.errors import UsageError
from assistant.models.relnet import DualRelNet, LiteRelNet, RelNet, RelNetConfig, build_relnet

CHECKPOINT_FORMAT = "assistant-relnet-checkpoint/1"


RELNET_RETRAIN = "assistant train relnet --data DIR --out DIR"
SHIPPED_RELNET = Path(__file__).parent / "weights" / "relnet.pt"
"""The RelNet shipped with the package (float16, weights only; card in `weights/RELNET_CARD.md`)."""


def save_checkpoint(path: Path, payload: dict[str, Any], fmt: str = CHECKPOINT_FORMAT) -> None:
    """Write atomically (a reader or a resumed run never sees a half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": fmt, **payload}, tmp)
    os.replace(tmp, path)


NUMPY_RNG_GLOBALS = (np._core.multiarray._reconstruct, np.ndarray, np.dtype, type(np.dtype(np.uint32)))
"""What a checkpoint may hold besides tensors and plain data: numpy's RNG state (`run_state.rng_state`)."""


def safe_load(path: Path) -> Any:
    """`torch.load` that never runs pickled code: tensors, plain containers and numpy RNG states only.

    A foreign pickle (a whole pickled module, arbitrary objects) raises instead of executing.
    """
    with torch.serialization.safe_globals(list(NUMPY_RNG_GLOBALS)):
        return torch.load(path, map_location="cpu", weights_only=True)


def read_checkpoint(path: Path, fmt: str = CHECKPOINT_FORMAT, what: str = "RelNet",
                    retrain: str = RELNET_RETRAIN) -> dict[str, Any]:
    """The raw checkpoint dict, after checking that it is one of ours, of format `fmt`.

    `what` and `retrain` name the network and the command that makes a new file, for messages.
    """
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{what} checkpoint {path} does not exist; train one with: {retrain}")
    try:
        data = safe_load(path)
    except Exception as error:  # torch raises many types for a corrupt / foreign file
        raise UsageError(f"{path} is not a readable checkpoint ({type(error).__name__}: {error})") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found != fmt:
        raise UsageError(f"{path} is a checkpoint of format {found!r}, but this version reads {fmt!r}; "
                         f"retrain with: {retrain}")
    for key in ("config", "model"):
        if key not in data:
            raise UsageError(f"{path} lacks the field {key!r}; it is not a complete {what} checkpoint")
    return data


def model_from_checkpoint(data: dict[str, Any], where: str = "checkpoint") -> RelNet | LiteRelNet | DualRelNet:
    try:
        config = RelNetConfig.from_json(data["config"])
    except (TypeError, ValueError) as error:
        raise UsageError(f"{where}: bad RelNet config ({error})") from None
    model = build_relnet(config)
    try:
        model.load_state_dict(data["model"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise UsageError(f"{where}: the weights do not fit a RelNet of config {config.to_json()} ({first})") from None
    return model


def load_relnet(path: Path | None = None) -> tuple[RelNet | LiteRelNet | DualRelNet, dict[str, Any]]:
    """Eval-mode float32 RelNet from `path` (default: the shipped weights) and its metadata."""
    if path is None and not SHIPPED_RELNET.is_file():
        raise UsageError("no RelNet ships with this installation; give --relnet-weights FILE (a `train relnet` run's "
                         "last.pt or an `export relnet` file), or build one with "
                         "`assistant reproduce weights --until export_relnet`")
    path = Path(path) if path is not None else SHIPPED_RELNET
    data = read_checkpoint(path)
    data["model"] = {k: (v.float() if v.is_floating_point() else v) for k, v in data["model"].items()}
    model = model_from_checkpoint(data, where=str(path))
    model.eval()
    meta = {k: v for k, v in data.items() if k not in ("model", "optimizer", "scheduler", "rng")}
    meta["path"] = str(path)
    return model, meta


def export_weights(checkpoint: Path, out: Path, half: bool = False, fmt: str = CHECKPOINT_FORMAT,
                   what: str = "RelNet", retrain: str = RELNET_RETRAIN, extra: dict[str, Any] | None = None) -> None:
    """Weights-only file (model + config + step + metrics), optionally float16 to halve its size."""
    data = read_checkpoint(checkpoint, fmt, what, retrain)
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in data["model"].items()}
    save_checkpoint(out, {"config": data["config"], "model": state, "step": data.get("step", 0),
                          "train": data.get("train"), "metrics": data.get("metrics", []), **(extra or {})}, fmt)
