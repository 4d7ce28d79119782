"""`assistant dataset generate`: synthetic training / validation / test splits."""

from __future__ import annotations

import argparse
from pathlib import Path

from assistant.cli.executor_options import add_executor_options, executor_from_args
from assistant.cli.options import add_output_options
from assistant.cli.output import print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    dataset = subparsers.add_parser("dataset", help="generate synthetic datasets")
    commands = dataset.add_subparsers(dest="dataset_command", metavar="COMMAND", required=True)
    generate = commands.add_parser(
        "generate",
        help="render scenes with relational box annotations (resumable)",
        description="Render random settled tabletop scenes from several viewpoints with boxes and every pairwise "
        "relation. The test split uses held-out objects and tablecloths and carries ground-truth placement "
        "distributions. Rerun the same command to resume after an interruption.",
    )
    generate.add_argument("--scenes", type=int, required=True, help="number of scenes")
    generate.add_argument("--views", type=int, default=3, help="camera views per scene (default 3)")
    generate.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    generate.add_argument("--split", choices=("train", "val", "test"), default="train", help="which split (default train)")
    generate.add_argument("--out", type=Path, required=True, help="output folder")
    generate.add_argument("--workers", type=int, help="local worker processes (default: one per core, at most 8)")
    generate.add_argument("--width", type=int, default=320, help="image width (default 320)")
    generate.add_argument("--height", type=int, default=240, help="image height (default 240)")
    generate.add_argument("--size-jitter", type=float, default=0.0, metavar="J",
                          help="draw each object at another size: footprint and height x U(1-J, 1+J), J in 0..0.5 "
                          "(default 0: catalog sizes), so size stops telling a container from a support")
    generate.add_argument("--random-shapes", type=float, default=0.0, metavar="P",
                          help="with probability P per scene, draw each container and support that cannot be held "
                          "(tray, box, book...) at a random size and colour, so only its rim tells inside from "
                          "on top (default 0; train and val splits)")
    add_executor_options(generate, "scene")
    add_output_options(generate, "print the report as JSON")
    generate.set_defaults(handler=_generate)


def _generate(args: argparse.Namespace) -> int:
    from assistant.dataset.generate import GenerationRequest, default_workers, generate_dataset
    from assistant.outputs import check_output_folder

    check_output_folder(args.out, "--out")
    workers = default_workers() if args.workers is None else args.workers
    request = GenerationRequest(out=args.out, split=args.split, scenes=args.scenes, views=args.views, seed=args.seed,
                                width=args.width, height=args.height, workers=workers, size_jitter=args.size_jitter,
                                random_shapes=args.random_shapes)
    with executor_from_args(args, workers) as executor:  # before anything is written: a missing Ray is exit 6
        report = generate_dataset(request, progress=not args.quiet, executor=executor)
    if args.json:
        print_json(report.to_json())
    else:
        counts = ", ".join(f"{k} {v}" for k, v in report.relation_counts.items())
        print(f"{report.out}: {report.scenes_total} scenes, {report.images} images "
              f"({report.scenes_made} made now, {report.scenes_resumed} already there) in {report.seconds:.1f} s "
              f"= {report.scenes_per_second:.2f} scenes/s")
        print(f"pairwise relations: {counts}")
    return 0
