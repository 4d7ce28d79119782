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
