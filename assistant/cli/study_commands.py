"""`assistant study make | replay | report`: scripted user studies like the paper's (11 x 20 on a robot).

    assistant study make --participants 11 --trials 20 --seed 2020 --out studies/paper.json
    assistant study replay studies/paper.json --out runs/paper --speech audio --heatmaps oracle
    assistant study replay studies/paper.json --out runs/paper_kinect --depth-noise kinect
    assistant study report runs/paper              # table, failure breakdown, runs/paper/figure.png
    assistant study report runs/paper --json
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from assistant.cli.output import print_json
from assistant.cli.sensor_options import add_scene_knowledge_option, add_sensor_arguments, sensor_from_args
from assistant.errors import UsageError
from assistant.outputs import check_output_file, check_output_folder
from assistant.language.grammar import load_vocabulary
from assistant.motion.profiles import DEFAULT_ROBOT, PROFILES
from assistant.pipeline.run import HEATMAP_CHOICES
from assistant.speech.engines import find_acoustic_model, make_recognizer
from assistant.study.log import read_log
from assistant.study.make import MakeSettings, make_study
from assistant.study.replay import SPEECH_MODES, ReplaySettings, replay_study
from assistant.study.report import summarize, write_figure
from assistant.study.study_file import load_study


def register(subparsers: argparse._SubParsersAction) -> None:
    study = subparsers.add_parser("study", help="scripted user studies: make, replay, report")
    commands = study.add_subparsers(dest="study_command", metavar="COMMAND", required=True)

    make = commands.add_parser("make", help="write a study file like the paper's protocol")
    make.add_argument("--participants", type=int, default=11)
    make.add_argument("--trials", type=int, default=20, help="trials per participant (default 20)")
    make.add_argument("--seed", type=int, default=0)
    make.add_argument("--gripper-width", type=float, default=0.08, help="metres (default 0.08)")
    make.add_argument("--out", type=Path, required=True, help="study file to write (JSON)")
    add_sensor_arguments(make)  # written into the study file's `sensor`
    add_scene_knowledge_option(make, "perceived")  # written into the study file's `scene_knowledge`
    make.set_defaults(handler=_make)

    replay = commands.add_parser("replay", help="run every trial of a study file through the pipeline (resumable)")
    replay.add_argument("study", type=Path, metavar="FILE")
    replay.add_argument("--out", type=Path, required=True, help="replay folder (rerun on it to resume)")
    replay.add_argument("--speech", choices=SPEECH_MODES, default="text",
                        help="text: parse the phrasing; audio: synthesize it with espeak-ng and recognize it")
    replay.add_argument("--robot", default=DEFAULT_ROBOT, choices=sorted(PROFILES))
    replay.add_argument("--heatmaps", default="auto", choices=HEATMAP_CHOICES,
                        help="placement maps: model, oracle, uniform (a flat map) or auto (default auto)")
    add_sensor_arguments(replay, default_help="the study file's sensor, else none")
    add_scene_knowledge_option(replay, "the study file's scene_knowledge, else perceived")
    replay.add_argument("--repeats", type=int, default=2, help="times a participant repeats a not-understood instruction")
    replay.add_argument("--acoustic-model", type=Path, metavar="DIR",
                        help="--speech audio: an adapted PocketSphinx model (assistant train asr)")
    replay.add_argument("--json", action="store_true", help="print a summary as JSON")
    replay.set_defaults(handler=_replay)

    report = commands.add_parser("report", help="Table IV, Fig. 7 and the failure breakdown of a replay")
    report.add_argument("folder", type=Path, metavar="DIR")
    report.add_argument("--figure", type=Path, help="bar chart PNG (default DIR/figure.png)")
    report.add_argument("--json", action="store_true")
    report.set_defaults(handler=_report)


def _make(args: argparse.Namespace) -> int:
    check_output_file(args.out, "--out")
    command = "assistant study make " + shlex.join(
        ["--participants", str(args.participants), "--trials", str(args.trials), "--seed", str(args.seed),
         "--out", str(args.out)])
    sensor = sensor_from_args(args)
    if not sensor.is_perfect:
        command += " " + shlex.join(["--depth-noise", sensor.depth_noise,
                                     "--camera-calibration-error", sensor.calibration.to_text()])
    knowledge = args.scene_knowledge or "perceived"
    if knowledge != "perceived":
        command += " " + shlex.join(["--scene-knowledge", knowledge])
    study = make_study(MakeSettings(args.participants, args.trials, args.seed, args.gripper_width), load_vocabulary(),
                       command=command)
    study = replace(study, sensor=sensor, scene_knowledge=knowledge)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(study.to_text())
    counts: dict[str, int] = {}
    for _, trial in study.trials():
        counts[trial.relation.value] = counts.get(trial.relation.value, 0) + 1
    print(f"assistant: wrote {args.out}: {len(study.participants)} participants, {len(study.trials())} trials "
          f"({', '.join(f'{k} {v}' for k, v in counts.items())})", file=sys.stderr)
    return 0


def _replay(args: argparse.Namespace) -> int:
    check_output_folder(args.out, "--out")
    study = load_study(args.study)
    vocabulary = load_vocabulary()
    model = find_acoustic_model(args.acoustic_model)  # $ASSISTANT_ACOUSTIC_MODEL too: recorded either way
    model = None if model is None else str(model.resolve())
    settings = ReplaySettings(args.speech, args.robot, args.heatmaps, args.repeats, model,
                              sensor=sensor_from_args(args, default=study.sensor),
                              scene_knowledge=args.scene_knowledge or study.scene_knowledge)
    result = replay_study(study, args.out, settings, vocabulary,
                          recognizer_factory=lambda: make_recognizer("pocketsphinx", vocabulary, acoustic_model=model),
                          progress=not args.json)
    if result.repaired:
        print("assistant: note: cut a torn last line (an interrupted write) from the log", file=sys.stderr)
    if args.json:
        print_json({"log": str(result.log), "total": result.total, "done_before": result.done_before, "ran": result.ran})
    else:
        print(f"assistant: {result.total} trials in {result.log} ({result.done_before} were done before, "
              f"{result.ran} ran now); next: assistant study report {args.out}", file=sys.stderr)
    return 0


def _report(args: argparse.Namespace) -> int:
    log = args.folder / "trials.jsonl"
    if not log.exists():
        raise UsageError(f"no trial log {log}; run `assistant study replay FILE --out {args.folder}` first")
    figure = check_output_file(args.figure or args.folder / "figure.png", "--figure", (".png", ".pdf", ".svg"))
    contents = read_log(log)
    if not contents.records:
        raise UsageError(f"{log} holds no finished trial yet")
    report = summarize(contents.records)
    figure = write_figure(report, figure)
    if args.json:
        print_json({**report.to_json(), "figure": str(figure), "torn_last_line": contents.torn})
    else:
        print(report.to_markdown())
        print(f"assistant: wrote {figure}", file=sys.stderr)
    return 0
