"""Which torch device a command computes on: `--device auto|cpu|cuda`, one meaning everywhere.

`auto` takes the GPU when torch sees one and the CPU otherwise; `cuda` insists on a GPU and
fails with the fix when there is none. Models are stored and loaded on the CPU; a command moves
its model and its batches to the device and its results back, so files and figures do not
depend on where they were computed (beyond floating-point rounding on a GPU).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from assistant.errors import UsageError

if TYPE_CHECKING:
    import torch

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str = "auto") -> "torch.device":
    """The torch device for a `--device` value (raises UsageError naming the fix)."""
    import torch  # here, so that the command line can list DEVICES without loading torch

    if name not in DEVICES:
        raise UsageError(f"--device {name!r}: choose one of {', '.join(DEVICES)}")
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise UsageError("--device cuda: torch sees no CUDA device here (a CPU build of torch, or no GPU); "
                         "use --device cpu or --device auto")
    return torch.device("cuda")


def model_device(model: "torch.nn.Module") -> "torch.device":
    """Where a model's parameters are."""
    return next(model.parameters()).device
