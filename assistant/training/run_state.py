"""What every resumable training loop shares: RNG snapshots and rotating step checkpoints."""

from __future__ import annotations

import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from assistant.models.checkpoint import save_checkpoint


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
