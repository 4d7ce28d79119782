"""The `assistant` console script: a thin layer of argparse over the library.

Each command group lives in its own module with `register(subparsers)`; the list below is the
one place that says which groups exist (no registration by import side effects).

    assistant scene objects --json
    assistant scene show --seed 3 --out scene.png
    assistant dataset generate --scenes 20 --views 3 --seed 7 --out data/demo
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

from assistant import __version__
from assistant.cli import (dataset_commands, model_commands, perception_commands, reproduce_commands, run_commands,
                          scene_commands, spatial_commands, speech_commands, study_commands)
from assistant.errors import AssistantError, UsageError

COMMAND_MODULES = (run_commands, scene_commands, dataset_commands, model_commands, spatial_commands, speech_commands,
                   study_commands, reproduce_commands, perception_commands)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="assistant",
        description="Voice-instruction robot assistant that places objects by spatial relations.",
    )
    parser.add_argument("--version", action="version", version=f"assistant {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMAND_MODULES:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, dispatch, and turn expected failures into a message and an exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_numbers(args)
        return int(args.handler(args) or 0)
    except AssistantError as error:
        print(f"assistant: error: {error}", file=sys.stderr)
        return error.exit_code
    except BrokenPipeError:  # `assistant ... | head`: the reader left, nothing to report
        sys.stdout = open(os.devnull, "w")
        return 0
    except KeyboardInterrupt:
        print("assistant: interrupted", file=sys.stderr)
        return 130


def _check_numbers(args: argparse.Namespace) -> None:
    """Checks every command's numeric options share, before any work: a number option is finite (argparse reads
    "nan" and "inf" as floats, which then poison a draw or a mean), and a seed option (`--seed`, `--sample-seed`,
    `--first-seed`, ...) is zero or positive (NumPy refuses negative seeds deep inside the work)."""
    for name, value in sorted(vars(args).items()):
        option = f"--{name.replace('_', '-')}"
        if isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"{option} is {value}; give a finite number")
        if (name == "seed" or name.endswith("_seed")) and isinstance(value, int) and value < 0:
            raise UsageError(f"{option} is {value}; a seed must be zero or positive")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
