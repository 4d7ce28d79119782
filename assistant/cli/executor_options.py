"""`--executor local|ray` and `--ray-address ADDR`: where a command's items run (one meaning on every command).

    assistant dataset generate --scenes 1500 --out /shared/data/train --executor ray --ray-address auto
    assistant cache teacher --data /shared/data/train --out /shared/cache/train --executor ray

Parsing imports no Ray: `executor_from_args` imports it when `--executor ray` runs, so the install
without the extra keeps working. See `assistant.executors` and docs/scaling.md.
"""

from __future__ import annotations

import argparse

from assistant.executors import EXECUTORS, Executor, ExecutorSettings, open_executor

EXECUTOR_COMMANDS = ("dataset generate", "cache teacher", "eval placement", "eval chains", "study replay",
                     "reproduce weights")
"""The commands that take the options (tests/test_executors.py checks each)."""


def add_executor_options(parser: argparse.ArgumentParser, item: str = "item") -> None:
    """Add `--executor` and `--ray-address` to a command whose `item`s (scenes, trials, ...) are independent."""
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help=f"local: in this process or its local pool (default); ray: one Ray task per {item} "
                        "(pip install -e '.[ray]'), the same results")
    parser.add_argument("--ray-address", metavar="ADDR",
                        help="with --executor ray: the cluster (auto: the one `ray start --head` made here or "
                        "$RAY_ADDRESS; HOST:6379; ray://HOST:10001); default: a Ray instance of this command's own "
                        "on this machine")


def executor_settings_from_args(args: argparse.Namespace, workers: int = 1) -> ExecutorSettings:
    """The settings the options ask for (a UsageError for --ray-address without --executor ray)."""
    return ExecutorSettings(args.executor, address=args.ray_address, workers=workers)


def executor_from_args(args: argparse.Namespace, workers: int = 1) -> Executor:
    """The executor the options ask for, opened (Ray imported and connected); use it in a `with` block."""
    return open_executor(executor_settings_from_args(args, workers))


def executor_argv(args: argparse.Namespace) -> list[str]:
    """The options as command-line words again, for a command that runs others (`reproduce weights`)."""
    if args.executor == "local":
        return []
    return ["--executor", args.executor, *(["--ray-address", args.ray_address] if args.ray_address else [])]
