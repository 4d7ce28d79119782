"""`assistant study make | replay | report`: scripted user studies like the paper's (11 x 20 on a robot).

    assistant study make --participants 11 --trials 20 --seed 2020 --out-file studies/paper.json
    assistant study make --pick --participants 3 --trials 10 --out-file studies/pick.json   # subjects on the table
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
from functools import partial
from pathlib import Path

from assistant.cli.executor_options import add_executor_options, executor_from_args
from assistant.cli.options import (ENGINE_HELP, add_engine_option, add_heatmaps_option, add_output_options,
                                   add_required_renamed, add_robot_option, add_voice_option, check_voice_option,
                                   lazy_choices, renamed)
from assistant.cli.output import print_json
from assistant.cli.sensor_options import add_scene_knowledge_option, add_sensor_arguments, sensor_from_args
from assistant.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    study = subparsers.add_parser("study", help="scripted user studies: make, replay, report")
    commands = study.add_subparsers(dest="study_command", metavar="COMMAND", required=True)

    make = commands.add_parser("make", help="write a study file like the paper's protocol")
    make.add_argument("--participants", type=int, default=11, help="participants (default 11)")
    make.add_argument("--trials", type=int, default=20, help="trials per participant (default 20)")
    make.add_argument("--seed", type=int, default=0, help="seed of the drawn scenes and phrasings (default 0)")
    make.add_argument("--gripper-width", type=float, default=0.08, help="metres (default 0.08)")
    make.add_argument("--pick", action="store_true", help="each subject starts on the table, at a free spot, and is "
                      "picked before it is placed (default: handed to the gripper, as in the paper)")
    add_required_renamed(make, "--out", "--out-file", type=Path, metavar="FILE", help="study file to write (JSON)")
    add_sensor_arguments(make)  # written into the study file's `sensor`
    add_scene_knowledge_option(make, None, "perceived")  # written into the study file's `scene_knowledge`
    add_output_options(make, "print what was written as JSON")
    make.set_defaults(handler=_make)

    replay = commands.add_parser("replay", help="run every trial of a study file through the pipeline (resumable)")
    replay.add_argument("study", type=Path, metavar="FILE")
    replay.add_argument("--out", type=Path, required=True, help="replay folder (rerun on it to resume)")
    lazy_choices(replay.add_argument("--speech", default="text", help="text: parse the phrasing; audio: synthesize "
                                     "it with espeak-ng and recognize it (default text)"),
                 "assistant.study.replay", "SPEECH_MODES")
    add_robot_option(replay)
    add_heatmaps_option(replay, help="placement maps: model, oracle, uniform (a flat map) or auto")
    add_sensor_arguments(replay, default_help="the study file's sensor, else none")
    add_scene_knowledge_option(replay, None, "the study file's scene_knowledge, else perceived")
    renamed(replay, "--repeats", replay.add_argument(
        "--retries", type=int, default=2, help="times a participant says a not-understood instruction again, "
        "0..2 (default 2)"))
    replay.add_argument("--acoustic-model", type=Path, metavar="DIR",
                        help="--speech audio: an adapted PocketSphinx model (assistant train asr)")
    add_engine_option(replay, "--speech audio: " + ENGINE_HELP)
    add_voice_option(replay)
    add_executor_options(replay, "trial")
    add_output_options(replay, "print a summary as JSON")
    replay.set_defaults(handler=_replay)

    report = commands.add_parser("report", help="Table IV, Fig. 7 and the failure breakdown of a replay")
    report.add_argument("folder", type=Path, metavar="DIR")
    report.add_argument("--figure", type=Path, help="bar chart PNG (default DIR/figure.png)")
    add_output_options(report, "print the table and the figure's path as JSON")
    report.set_defaults(handler=_report)


def _make(args: argparse.Namespace) -> int:
    from assistant.language.grammar import load_vocabulary
    from assistant.outputs import check_output_file
    from assistant.study.make import MakeSettings, make_study

    check_output_file(args.out_file, "--out-file")
    command = "assistant study make " + shlex.join(
        ["--participants", str(args.participants), "--trials", str(args.trials), "--seed", str(args.seed),
         "--out-file", str(args.out_file)])
    if args.pick:
        command += " --pick"
    sensor = sensor_from_args(args)
    if not sensor.is_perfect:
        command += " " + shlex.join(["--depth-noise", sensor.depth_noise,
                                     "--camera-calibration-error", sensor.calibration.to_text()])
    knowledge = args.scene_knowledge or "perceived"
    if knowledge != "perceived":
        command += " " + shlex.join(["--scene-knowledge", knowledge])
    study = make_study(MakeSettings(args.participants, args.trials, args.seed, args.gripper_width, pick=args.pick),
                       load_vocabulary(), command=command)
    study = replace(study, sensor=sensor, scene_knowledge=knowledge)
    args.out_file.parent.mkdir(parents=True, exist_ok=True)
    args.out_file.write_text(study.to_text())
    counts: dict[str, int] = {}
    for _, trial in study.trials():
        counts[trial.relation.value] = counts.get(trial.relation.value, 0) + 1
    where = "; subjects on the table" if study.subject_start == "table" else ""
    print(f"assistant: wrote {args.out_file}: {len(study.participants)} participants, {len(study.trials())} trials "
          f"({', '.join(f'{k} {v}' for k, v in counts.items())}){where}", file=sys.stderr)
    if args.json:
        print_json({"out_file": str(args.out_file), "participants": len(study.participants),
                    "trials": len(study.trials()), "per_relation": counts, "subject_start": study.subject_start})
    return 0


def _replay(args: argparse.Namespace) -> int:
    from assistant.language.grammar import load_vocabulary
    from assistant.outputs import check_output_folder
    from assistant.speech.engines import find_acoustic_model, make_recognizer, resolve_engine
    from assistant.study.replay import REPEAT_SPEED_STEPS, ReplaySettings, replay_study
    from assistant.study.study_file import load_study

    if not 0 <= args.retries < len(REPEAT_SPEED_STEPS):
        raise UsageError(f"--retries {args.retries}: give 0..{len(REPEAT_SPEED_STEPS) - 1}")
    check_voice_option(args)
    check_output_folder(args.out, "--out")
    study = load_study(args.study)
    vocabulary = load_vocabulary()
    model = find_acoustic_model(args.acoustic_model)  # $ASSISTANT_ACOUSTIC_MODEL too: recorded either way
    model = None if model is None else str(model.resolve())
    engine = resolve_engine(args.engine, acoustic_model=model)
    settings = ReplaySettings(args.speech, args.robot, args.heatmaps, args.retries, model,
                              sensor=sensor_from_args(args, default=study.sensor),
                              scene_knowledge=args.scene_knowledge or study.scene_knowledge, engine=engine,
                              voice=args.voice)
    with executor_from_args(args) as executor:  # before anything is written: a missing Ray is exit 6
        result = replay_study(study, args.out, settings, vocabulary,
                              recognizer_factory=partial(make_recognizer, engine, vocabulary, acoustic_model=model),
                              progress=not args.json, executor=executor)
    if result.repaired:
        print("assistant: note: cut a torn last line (an interrupted write) from the log", file=sys.stderr)
    summary = _replay_summary(result.log)
    if args.json:
        print_json({"log": str(result.log), "total": result.total, "done_before": result.done_before, "ran": result.ran,
                    **summary})
    else:
        pick = summary.get("pick")
        picks = (f", pick success {pick['picked']}/{pick['tried']}, placed {pick['placed']}/{pick['picked']} of "
                 "those picked" if pick else "")
        print(f"assistant: {result.total} trials in {result.log} ({result.done_before} were done before, "
              f"{result.ran} ran now): success {summary['successes']}/{result.total}{picks}; "
              f"next: assistant study report {args.out}", file=sys.stderr)
    return 0


def _replay_summary(log: Path) -> dict:
    """Success over the log's trials, and for subjects that started on the table the picks (`study report` has more)."""
    from assistant.study.log import read_log
    from assistant.study.report import summarize_picks

    records = read_log(log).records
    summary: dict = {"successes": sum(r.success for r in records)}
    pick = summarize_picks(records)
    if pick is not None:
        summary["pick"] = pick.to_json()
    return summary


def _report(args: argparse.Namespace) -> int:
    from assistant.outputs import check_output_file
    from assistant.study.log import read_log
    from assistant.study.report import summarize, write_figure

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
