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
    """`export NETWORK --checkpoint FILE [--out-file FILE] [--float32]`: one shape for every weights-only export."""
    from pathlib import Path

    from assistant.cli.options import add_output_options, renamed

    export = command_group(subparsers, "export", "write weights-only files")
    x = export.add_parser(network, help=f"weights-only {what} file (default: the shipped one)")
    x.add_argument("--checkpoint", type=Path, required=True, help="training checkpoint")
    renamed(x, "--out", x.add_argument("--out-file", type=Path, metavar="FILE",
                                       help=f"file to write (default: the package's shipped {what})"))
    x.add_argument("--float32", action="store_true", help="keep float32 (default float16, half the size)")
    add_output_options(x, "print the written file and its size as JSON")
    x.set_defaults(handler=handler)


def print_export(args: argparse.Namespace, written) -> None:
    """What an export command says: the file and its size (JSON under --json)."""
    from assistant.cli.output import print_json

    megabytes = round(written.stat().st_size / 1e6, 1)
    if args.json:
        print_json({"out_file": str(written), "megabytes": megabytes, "float16": not args.float32})
    else:
        print(f"{written}: {megabytes:.1f} MB")
