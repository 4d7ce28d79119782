"""`assistant reproduce weights`: the shipped weights' whole recipe in one resumable command.

    assistant reproduce weights --dry-run                 # the twenty-two commands it runs
    assistant reproduce weights --work runs/reproduce     # hours on 2 cores; rerun to continue
    assistant reproduce weights --quick --work runs/toy   # every stage at toy size, minutes
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from assistant.cli.executor_options import add_executor_options, executor_argv, executor_from_args
from assistant.cli.groups import command_group
from assistant.cli.options import add_output_options
from assistant.cli.output import print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    reproduce = command_group(subparsers, "reproduce", "rebuild shipped artefacts from scratch")
    r = reproduce.add_parser(
        "weights", help="the shipped Spatial-RelNet and RelNet from nothing: datasets, RelNets, caches, training",
        description="Run the model cards' chain of commands (datasets, the three RelNet teachers, the teacher "
        "caches, the two Spatial-RelNet trainings, export, the ImageNet RelNet and its control, export, "
        "evaluation next to the shipped weights) under --work. Done stages are skipped and an interrupted one "
        "resumes: rerun the same command to continue. The results are WORK/spatial_relnet.pt (use it with "
        "assistant run --spatial-weights) and WORK/relnet.pt (eval relnet --relnet-weights); the shipped files are "
        "not touched.")
    r.add_argument("--work", type=Path, default=Path("runs/reproduce"), help="folder for everything it makes "
                   "(default runs/reproduce)")
    r.add_argument("--quick", action="store_true", help="every stage at toy size (minutes): checks the chain, "
                   "not the weights")
    r.add_argument("--until", metavar="STAGE", help="stop after this stage (see --dry-run for the names)")
    r.add_argument("--threads", type=int, default=2, help="torch CPU threads of every stage (default 2)")
    r.add_argument("--dry-run", action="store_true", help="print the stages and their commands, run nothing")
    add_executor_options(r, "scene and cache image (the dataset and cache stages)")
    add_output_options(r, "print what each stage did as JSON")
    r.set_defaults(handler=_weights)


def _weights(args: argparse.Namespace) -> int:
    from assistant.training.recipe import QUICK_SCALE, RecipeScale, run_recipe, shipped_weights_recipe

    stages = shipped_weights_recipe(args.work, QUICK_SCALE if args.quick else RecipeScale(), threads=args.threads,
                                    executor=tuple(executor_argv(args)))
    if args.dry_run:
        for i, stage in enumerate(stages, 1):
            print(f"# {i}. {stage.name}: {stage.summary}\n{stage.shell()}")
        return 0
    with executor_from_args(args):  # Ray connected once here; every stage's own executor then shares it
        reports = run_recipe(stages, args.work, _invoke, until=args.until,
                             log=lambda line: print(f"reproduce: {line}", file=sys.stderr, flush=True))
    if args.json:
        print_json({"work": str(args.work), "stages": [vars(r) for r in reports]})
    else:
        for report in reports:
            print(f"{report.name}: {report.status} ({report.seconds:.0f} s)")
        if reports and reports[-1].name == stages[-1].name:
            print(f"result: {args.work / 'spatial_relnet.pt'}; Table II next to the shipped weights: "
                  f"{args.work / 'spatial_eval.md'}")
    return 0


def _invoke(argv: list[str]) -> int:
    """One stage in this process, with the parser every `assistant` command uses.

    What the stage prints goes to stderr with the progress, so stdout holds only the recipe's report.
    """
    from assistant.cli import build_parser

    stage = build_parser().parse_args(argv)
    with contextlib.redirect_stdout(sys.stderr):
        return int(stage.handler(stage) or 0)
