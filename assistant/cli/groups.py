"""Command groups several modules add to (`bench ...`, `eval ...`), created by whoever comes first."""

from __future__ import annotations

import argparse


def command_group(subparsers: argparse._SubParsersAction, name: str, help: str) -> argparse._SubParsersAction:
    """The sub-command list of group `name` (e.g. `bench`), creating the group on first use.

    Each module registers its own members (`bench asr`, `bench plan`, ...) without knowing the
    order in which modules register.
    """
    existing = subparsers.choices.get(name)
    if existing is None:
        existing = subparsers.add_parser(name, help=help)
        existing.set_defaults(**{f"_{name}_group": existing.add_subparsers(dest=f"{name}_command", metavar="COMMAND",
                                                                        required=True)})
    return existing.get_default(f"_{name}_group")


def export_command(subparsers: argparse._SubParsersAction, network: str, what: str, handler) -> None:
    """`export NETWORK --checkpoint FILE [--out FILE] [--float32]`: one shape for every weights-only export."""
    from pathlib import Path

    export = command_group(subparsers, "export", "write weights-only files")
    x = export.add_parser(network, help=f"weights-only {what} file (default: the shipped one)")
    x.add_argument("--checkpoint", type=Path, required=True, help="training checkpoint")
    x.add_argument("--out", type=Path, help=f"output file (default: the package's shipped {what})")
    x.add_argument("--float32", action="store_true", help="keep float32 (default float16, half the size)")
    x.set_defaults(handler=handler)
