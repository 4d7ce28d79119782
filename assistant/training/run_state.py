"""What every resumable training loop shares: starting or resuming, RNG snapshots, rotating checkpoints."""

from __future__ import annotations

import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from assistant.errors import UsageError
from assistant.models.checkpoint import read_checkpoint, save_checkpoint


def rng_state() -> dict:
    """torch / numpy / python RNG states, so a resumed run draws what an uninterrupted one would."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def save_step(out: Path, step: int, payload: dict[str, Any], fmt: str, keep: int) -> Path:
    """`out/step_NNNNNN.pt`, then `out/last.pt` replaced atomically; only the newest `keep` step files stay."""
    path = out / f"step_{step:06d}.pt"
    save_checkpoint(path, payload, fmt)
    tmp = out / "last.pt.tmp"
    shutil.copyfile(path, tmp)
    tmp.replace(out / "last.pt")
    for old in sorted(out.glob("step_*.pt"))[:-keep] if keep > 0 else []:
        old.unlink()
    return path


def start_or_resume(out: Path, resume: bool, config, must_match: tuple[str, ...], model, optimizer, scheduler,
                    fmt: str, what: str, retrain: str) -> tuple[int, list[dict]]:
    """(step, metrics) to start from: 0 for a new run in an empty `out`, else the state of `out/last.pt`.

    Refuses to resume a missing run, a run made with other `must_match` settings, and to start
    over a folder that already holds one (so no training is overwritten by accident).
    """
    last = out / "last.pt"
    if not resume:
        if last.exists():
            raise UsageError(f"{out} already holds a training run ({last}); pass --resume to continue it or use "
                             "another --out")
        return 0, []
    if not last.exists():
        raise UsageError(f"--resume: {last} does not exist; start without --resume")
    state = read_checkpoint(last, fmt, what, retrain)
    saved = state.get("train") or {}
    changed = [k for k in must_match if k in saved and saved[k] != getattr(config, k)]
    if changed:
        raise UsageError(f"--resume: {last} was trained with other settings ({', '.join(changed)}); "
                         "use the same settings or another --out")
    model.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    if scheduler is not None:
        scheduler.load_state_dict(state["scheduler"])
    set_rng_state(state["rng"])
    return int(state["step"]), list(state.get("metrics", []))
