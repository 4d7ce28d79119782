"""`assistant eval referring`: which-mug accuracy, questions asked and wrong moves over look-alike scenes."""

from __future__ import annotations

import argparse

from assistant.cli.groups import command_group
from assistant.cli.options import (ENGINE_HELP_NO_ADAPTED, add_engine_option, add_first_scene_option,
                                   add_output_options, add_voice_option, check_voice_option)
from assistant.cli.output import print_json
from assistant.cli.sensor_options import add_sensor_arguments, sensor_from_args
from assistant.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    evaluate = command_group(subparsers, "eval", "evaluate networks and the whole pipeline")
    referring = evaluate.add_parser(
        "referring", help="referent accuracy, questions and wrong moves with 2-3 objects of one type",
        description="Generated scenes with two or three objects of one type told apart by colour, size and place. "
        "Each is described as a person would ('the red mug', 'the leftmost mug', 'the mug next to the plate'); "
        "the type alone and a colour nobody has ('the purple mug') must be asked about. The words are resolved "
        "from the camera as `assistant run` resolves them; the arm is not driven. See docs/referring.md.")
    referring.add_argument("--scenes", type=int, default=60, help="number of scenes (default 60)")
    add_first_scene_option(referring, 0)
    referring.add_argument("--speech", choices=("text", "audio"), default="text",
                           help="text (default): the instructions as typed; audio: said by a synthesizer (--voice) "
                           "and heard with the scene's grammar (needs espeak-ng and sox)")
    add_voice_option(referring)
    add_engine_option(referring, ENGINE_HELP_NO_ADAPTED)
    add_sensor_arguments(referring)
    add_output_options(referring, "print the report as JSON")
    referring.set_defaults(handler=_eval_referring)


def _eval_referring(args: argparse.Namespace) -> int:
    from assistant.pipeline.evaluate_referring import evaluate_referring

    if args.scenes < 1:
        raise UsageError("--scenes must be at least 1")
    check_voice_option(args)
    report = evaluate_referring(args.scenes, args.first_scene, sensor_from_args(args), progress=not args.json,
                                speech=args.speech, voice=args.voice, engine=args.engine).to_json()
    if args.json:
        print_json(report)
        return 0
    print(f"{report['scenes']} scenes ({report['skipped_scenes']} skipped), {report['all']['instructions']} "
          f"instructions ({report['input']}), {report['seconds']:.0f} s")
    print("| words | instructions | referent accuracy | questions / instruction | wrong moves |\n|---|---|---|---|---|")
    for name, row in {**report["by_category"], **report["by_attribute"]}.items():
        accuracy = "-" if row["referent_accuracy"] is None else f"{row['referent_accuracy']:.3f}"
        print(f"| {name} | {row['instructions']} | {accuracy} | "
              f"{row['questions_per_instruction']:.3f} | {row['wrong_moves']} |")
    return 0
