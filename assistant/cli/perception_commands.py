"""`assistant bench perception`: build times of the perceived scene model and planning scene, and their errors.

    assistant bench perception --scenes 20 --json
    assistant bench perception --robot ur5 --scenes 10 --collision-checks 100
"""

from __future__ import annotations

import argparse

from assistant.cli.groups import command_group
from assistant.cli.options import add_first_scene_option, add_output_options, add_robot_option, renamed
from assistant.cli.output import print_json
from assistant.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = command_group(subparsers, "bench", "measure speed and accuracy of a stage")
    b = bench.add_parser(
        "perception", help="median time to build the perceived scene model and planning scene from one frame",
        description="For placement tasks K.. (--first-scene), render the 320x240 frame `assistant run` sees, time the "
        "scene model (perceive) and the planning scene's obstacles (the planning robot is loaded once, reported "
        "apart), and measure the perceived footprints against the true ones; optionally count false and missed "
        "collisions of random arm configurations against the exact world. Report the machine's load with it.")
    add_robot_option(b)
    renamed(b, "--frames", b.add_argument("--scenes", type=int, default=20,
                                          help="placement tasks whose frame is timed (default 20)"))
    add_first_scene_option(b, 0)
    b.add_argument("--collision-checks", type=int, default=0, metavar="N",
                   help="random configurations per frame checked in both collision worlds (default 0: none)")
    add_output_options(b, "print the report as JSON")
    b.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    if args.scenes < 1:
        raise UsageError("--scenes must be at least 1")
    if args.collision_checks < 0:
        raise UsageError("--collision-checks must be zero or positive")
    from assistant.pipeline.perception_bench import bench_perception

    report = bench_perception(args.robot, args.scenes, args.first_scene, args.collision_checks)
    if args.json:
        print_json(report)
        return 0
    for key, value in report.items():
        if isinstance(value, dict):
            for inner, item in value.items():
                print(f"{key + '.' + inner:44s} {item}")
        else:
            print(f"{key:44s} {value}")
    return 0
