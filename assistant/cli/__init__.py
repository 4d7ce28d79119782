"""The `assistant` console script: a thin layer of argparse over the library.

Each command group lives in its own module with `register(subparsers)`; the list below is the
one place that says which groups exist (no registration by import side effects).

    assistant scene objects --json
    assistant scene show --scene-seed 3 --figure scene.png
    assistant dataset generate --scenes 20 --views 3 --seed 7 --out data/demo
"""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import math
import os
import sys
from collections.abc import Iterator, Sequence

from assistant import __version__
from assistant.cli import (dataset_commands, model_commands, perception_commands, referring_commands,
                          reproduce_commands, run_commands, scene_commands, session_commands, spatial_commands,
                          speech_commands, study_commands)
from assistant.cli.options import RENAMED_NOTES, HelpFormatter
from assistant.cli.output import error_json, print_json
from assistant.errors import AssistantError, UsageError

COMMAND_MODULES = (run_commands, scene_commands, dataset_commands, model_commands, spatial_commands, speech_commands,
                   study_commands, reproduce_commands, perception_commands, session_commands, referring_commands)


class CommandLineError(UsageError):
    """What argparse refuses (an unknown flag, a missing or malformed value), raised instead of exiting there,
    so that it leaves like every other error (and as JSON under --json)."""

    def __init__(self, message: str, usage: str, prog: str) -> None:
        super().__init__(message)
        self.usage, self.prog = usage, prog


_RAISE_COMMAND_LINE_ERRORS = contextvars.ContextVar("raise_command_line_errors", default=False)


class CommandParser(argparse.ArgumentParser):
    """argparse's parser (sub-commands too); inside `main` it raises `CommandLineError` where argparse would print
    and exit, and elsewhere (`build_parser().parse_args` in a script or test) it behaves as argparse does."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        if _RAISE_COMMAND_LINE_ERRORS.get():
            raise CommandLineError(message, self.format_usage(), self.prog)
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line. Building it imports no torch, OpenCV or simulator: each command imports what it
    needs when it runs (so `assistant --help` is quick; tests/test_cli_grammar.py checks it)."""
    parser = CommandParser(
        prog="assistant",
        description="Voice-instruction robot assistant that places objects by spatial relations.",
    )
    parser.add_argument("--version", action="version", version=f"assistant {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMAND_MODULES:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, dispatch, and turn expected failures into a message and an exit code.

    The message goes to stderr; under --json the error is also a JSON object on stdout,
    `{"ok": false, "message": ..., "exit_code": N}`, for command-line mistakes too.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in argv
    raising = _RAISE_COMMAND_LINE_ERRORS.set(True)
    try:
        try:
            args = build_parser().parse_args(argv)
        finally:
            _RAISE_COMMAND_LINE_ERRORS.reset(raising)
        as_json = bool(getattr(args, "json", False))
        quiet = bool(getattr(args, "quiet", False))
        for note in [] if quiet else getattr(args, RENAMED_NOTES, None) or []:
            print(f"assistant: note: {note}", file=sys.stderr)
        _check_numbers(args)
        with _quiet(quiet):
            return int(args.handler(args) or 0)
    except CommandLineError as error:
        sys.stderr.write(error.usage)
        print(f"{error.prog}: error: {error}", file=sys.stderr)
        if as_json:
            print_json(error_json(str(error), error.exit_code))
        return error.exit_code
    except AssistantError as error:
        print(f"assistant: error: {error}", file=sys.stderr)
        if as_json and not getattr(error, "reported_as_json", False):
            print_json(error_json(str(error), error.exit_code))
        return error.exit_code
    except BrokenPipeError:  # `assistant ... | head`: the reader left, nothing to report
        sys.stdout = open(os.devnull, "w")
        return 0
    except KeyboardInterrupt:
        print("assistant: interrupted", file=sys.stderr)
        if as_json:
            print_json(error_json("interrupted", 130))
        return 130
    except Exception as error:  # a bug: its traceback follows; a JSON reader still gets its line
        if as_json:
            print_json(error_json(f"internal error: {type(error).__name__}: {error}", 1))
        raise


@contextlib.contextmanager
def _quiet(quiet: bool) -> Iterator[None]:
    """`--quiet`: what the command writes to stderr (progress bars, notes) goes nowhere; errors are printed by
    `main` after this block, so they still show."""
    if not quiet:
        yield
        return
    with open(os.devnull, "w") as sink, contextlib.redirect_stderr(sink):
        yield


LIMITS = {"limit": "--limit", "max_images": "--limit", "max_examples": "--limit", "val_limit": "--val-limit"}
"""The options that keep only the first N items (destination -> flag): N is 1 or more, never 0 for "all"."""


def _check_numbers(args: argparse.Namespace) -> None:
    """Checks every command's numeric options share, before any work: a number option is finite (argparse reads
    "nan" and "inf" as floats, which then poison a draw or a mean), and a seed option (`--seed`, `--scene-seed`,
    `--first-scene`) is zero or positive (NumPy refuses negative seeds deep inside the work), and a `--limit` is 1 or
    more (0 would read as "all" in one command and "none" in another)."""
    for name, value in sorted(vars(args).items()):
        option = f"--{name.replace('_', '-')}"
        if isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"{option} is {value}; give a finite number")
        if (name in ("seed", "first_scene") or name.endswith("_seed")) and isinstance(value, int) and value < 0:
            raise UsageError(f"{option} is {value}; a seed must be zero or positive")
        if name in LIMITS and isinstance(value, int) and value < 1:
            raise UsageError(f"{LIMITS[name]} is {value}; give 1 or more, or leave it out for all of them")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
