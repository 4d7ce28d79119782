"""`assistant run`: say or type an instruction and watch the simulated arm carry it out.

    assistant run --text "place the mug to the right of the box"
    assistant run --wav recordings/pos_006.wav --scene-seed 4 --out runs/one --json
    assistant run --mic --scene my_scene.json --robot ur5 --rate
    assistant run --text "place the mug to the right of the box" --depth-noise kinect --camera-calibration-error typical
    assistant eval placement --robot ur5 --heatmaps uniform --depth-noise kinect --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from assistant.cli.executor_options import add_executor_options, executor_from_args
from assistant.cli.groups import command_group
from assistant.cli.options import (add_first_scene_option, add_heatmaps_option, add_output_options,
                                   add_recognizer_options, add_robot_option, add_scene_options,
                                   add_spatial_weights_option, lazy_choices, renamed, scene_from_args)
from assistant.cli.output import print_json, reported
from assistant.cli.sensor_options import add_scene_knowledge_option, add_sensor_arguments, sensor_from_args
from assistant.errors import AssistantError, OutputError, UsageError
from assistant.placement.settings import SamplerSettings


HEATMAP_HELP = ("placement maps: Spatial-RelNet (model), the relation oracle, uniform (a flat map through the same "
                "sampler and masks), or auto (model when its weights exist)")


class PlacementFailed(AssistantError):
    """The arm finished, but the placement does not form the asked relation (or the arm could not finish)."""

    exit_code = 7


def register(subparsers: argparse._SubParsersAction) -> None:
    run = subparsers.add_parser(
        "run",
        help="carry out one spoken or typed instruction with the simulated arm",
        description="Understand an instruction, predict where the held object should go, place it with the arm "
        "and rate the result. Without --scene or --scene-seed, a default scene (box, bowl, book, plate, can) is used "
        "and the instruction's subject starts in the gripper.",
    )
    source = run.add_mutually_exclusive_group(required=True)
    source.add_argument("--text", help='the instruction, e.g. "place the mug to the right of the box"')
    source.add_argument("--wav", type=Path, metavar="FILE", help="a recorded instruction (WAV, any rate)")
    source.add_argument("--mic", action="store_true", help="listen on the microphone until you stop speaking")
    add_scene_options(run)
    add_robot_option(run)
    add_heatmaps_option(run, help=HEATMAP_HELP)
    add_spatial_weights_option(run)
    renamed(run, "--sample-seed", run.add_argument("--seed", type=int, default=0,
                                                   help="seed of the placement draw and the sensor noise (default 0)"))
    add_sensor_arguments(run)
    add_scene_knowledge_option(run)
    run.add_argument("--out", type=Path, help="write before/heatmap/after images and trial.json here")
    run.add_argument("--rate", action="store_true", help="ask me for a Likert score and success after the place")
    run.add_argument("--gui", action="store_true", help="watch it in PyBullet's window (needs a display)")
    add_recognizer_options(run)
    run.add_argument("--listen-any", action="store_true",
                     help="with --wav/--mic, listen for every object, not only the held one and those on the table")
    add_output_options(run, "print the trial record as JSON")
    run.set_defaults(handler=_run)

    evaluate = command_group(subparsers, "eval", "evaluate networks and the whole pipeline")
    placements = evaluate.add_parser("placement", help="end-to-end place success per relation over seeded scenes")
    add_robot_option(placements)
    add_heatmaps_option(placements, help=HEATMAP_HELP)
    add_spatial_weights_option(placements)
    placements.add_argument("--scenes", type=int, default=60, help="number of tasks; relations cycle (default 60)")
    add_first_scene_option(placements, 0)
    lazy_choices(placements.add_argument("--task-set", default="standard",
                            help="standard: the generated scenes; cluttered: the same tasks among 5-8 objects with "
                            "test-only distractors, a held-out tablecloth and the camera turned 8-25 degrees and "
                            "raised to 32-62 degrees (default standard)"), "assistant.pipeline.evaluate", "TASK_SETS")
    add_sensor_arguments(placements)
    add_scene_knowledge_option(placements)
    add_executor_options(placements, "task")
    add_output_options(placements, "print the report as JSON")
    placements.set_defaults(handler=_eval_placement)

    sampling = evaluate.add_parser(
        "sampling", help="the oracle's Likert where the sampler puts the object, without moving the arm",
        description="For each placement task (the tasks of `eval placement`), draw the candidates the arm would "
        "get and rate the first one (and the first four) with the simulated rater; fast, for comparing heatmaps "
        "and sampler settings. Use other seeds than the end-to-end evaluation's when choosing settings.")
    add_heatmaps_option(sampling, help=HEATMAP_HELP)
    add_spatial_weights_option(sampling)
    add_robot_option(sampling, help="whose reach map masks")
    sampling.add_argument("--scenes", type=int, default=60, help="number of tasks; relations cycle (default 60)")
    add_first_scene_option(sampling, 100)
    defaults = SamplerSettings()
    sampling.add_argument("--sharpness", type=float, default=defaults.sharpness,
                          help=f"weight = map ** sharpness (default {defaults.sharpness})")
    sampling.add_argument("--near-scale", type=float, default=defaults.near_scale,
                          help=f"metres of the nearness weight (default {defaults.near_scale})")
    sampling.add_argument("--no-nearness", action="store_true", help="the map alone: no nearness weight, no 35 cm limit")
    sampling.add_argument("--draw-order", action="store_true", help="hand candidates on in draw order, not best first")
    add_scene_knowledge_option(sampling)
    add_output_options(sampling, "print the report as JSON")
    sampling.set_defaults(handler=_eval_sampling)

    distractors = evaluate.add_parser(
        "distractors", help="how often a map's mode is drawn to an object of the reference's colour",
        description="Generated scenes with a distractor painted in the reference's colour 20-26 cm away; for each "
        "relation the reference affords, is the map's mode nearer the distractor than the reference? Compare "
        "--heatmaps model against --heatmaps oracle (whose rate is what the geometry alone gives).")
    add_heatmaps_option(distractors, default="model", help=HEATMAP_HELP)
    distractors.add_argument("--scenes", type=int, default=60, help="number of cases (default 60)")
    distractors.add_argument("--distractor-colour", choices=("same", "different"), default="same",
                             help="same: the distractor wears the reference's colour (default); different: the "
                             "control, the same scenes with the distractor in another colour")
    add_first_scene_option(distractors, 0)
    add_output_options(distractors, "print the report as JSON")
    distractors.set_defaults(handler=_eval_distractors)

    bench = command_group(subparsers, "bench", "measure speed and accuracy of a stage")
    plan = bench.add_parser("plan", help="IK, planning and end-to-end (text to release) times, medians")
    add_robot_option(plan)
    renamed(plan, "--trials", plan.add_argument("--repeats", type=int, default=20,
                                                help="random places timed through IK and planning (default 20)"))
    renamed(plan, "--tasks", plan.add_argument("--scenes", type=int, default=12,
                                               help="placement tasks run end to end, text to release (default 12)"))
    add_first_scene_option(plan, 0)
    plan.add_argument("--seed", type=int, default=0, help="seed of the random places (default 0)")
    add_output_options(plan, "print the report as JSON")
    plan.set_defaults(handler=_bench_plan)



def _instruction(args: argparse.Namespace, spec):
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.pipeline.run import listening_context
    from assistant.speech.audio import read_wav
    from assistant.speech.engines import describe_recognizer, make_recognizer
    from assistant.speech.understanding import understand

    vocabulary = load_vocabulary()
    parser = Parser(vocabulary)
    if args.text is not None:
        return parser.parse(args.text), None
    if args.mic:
        from assistant.speech.microphone import check_microphone, record_utterance

        check_microphone()  # before the recognizer loads: a missing device is said at once
    else:
        audio = read_wav(args.wav)
    recognizer = make_recognizer(args.engine, vocabulary, args.vosk_model, acoustic_model=args.acoustic_model)
    print(f"assistant: engine: {describe_recognizer(recognizer)}", file=sys.stderr)
    if args.mic:
        print("assistant: listening... (speak now)", file=sys.stderr)
        audio = record_utterance()
    context = None if args.listen_any else listening_context(spec)
    if context is not None:
        print(f"assistant: listening for {context.describe()} (--listen-any: every object)", file=sys.stderr)
    heard = understand(audio, recognizer, parser, context)
    instruction = heard.instruction_or_raise()
    return instruction, heard.recognition.transcript if heard.recognition else None


def _run(args: argparse.Namespace) -> int:
    from assistant.outputs import check_output_folder, write_text
    from assistant.pipeline.run import RunRequest, check_named_weights, run_instruction
    from assistant.scene.rating import ask_human_rating
    from assistant.scene.world import check_display

    if args.rate and args.quiet:
        raise UsageError("--rate asks for the score on stderr, which --quiet silences; drop one of them")
    if args.out is not None:
        check_output_folder(args.out, "--out")  # before the arm moves, so no result is lost to a bad path
    if args.gui:
        check_display()  # in seconds, before any work: PyBullet would wait forever for a missing display
    spec, label = scene_from_args(args)
    if args.scene is None and args.scene_seed is None and args.seed:  # easily meant as generated scene N
            print(f"assistant: note: --seed {args.seed} seeds the placement draw in the default scene; "
                  f"generated scene {args.seed} is --scene-seed {args.seed}", file=sys.stderr)
    sensor = sensor_from_args(args)
    check_named_weights(args.heatmaps, args.spatial_weights)
    instruction, transcript = _instruction(args, spec)
    request = RunRequest(instruction, spec, label, robot=args.robot, heatmaps=args.heatmaps,
                         spatial_weights=args.spatial_weights, seed=args.seed, out=args.out, transcript=transcript,
                         gui=args.gui, sensor=sensor, scene_knowledge=args.scene_knowledge)
    try:
        trial = run_instruction(request)
    except AssistantError as error:
        _record_failure(args, request, error)
        raise
    if args.rate:
        trial = trial.with_rating(ask_human_rating(sys.stdin, sys.stderr, suggested=trial.rating))
        if trial.rating is not None and trial.rating.rater == "simulated":
            print("assistant: note: no rating was given (end of input); the record keeps the simulated rater's",
                  file=sys.stderr)
        if args.out is not None:  # trial.json was written before the person rated
            write_text(args.out / "trial.json", json.dumps(trial.to_json(), indent=1) + "\n", "--out")
    for note in trial.notes:
        print(f"assistant: note: {note}", file=sys.stderr)
    failure = None if trial.success else PlacementFailed(
        f"the placement failed ({trial.status}; likert {trial.to_json()['likert']}"
        + "".join(f"; {d.describe()}" for d in (trial.rating.disturbed if trial.rating else ())) + ")")
    if args.json:  # a failed place is its record, with the error's fields
        print_json(trial.to_json() if failure is None else
                   {**trial.to_json(), "ok": False, "message": str(failure), "exit_code": failure.exit_code})
    else:
        _print_summary(trial.to_json())
    if args.out is not None:
        if not (args.out / "trial.json").exists():  # a trial that ended before its images (a failed pick)
            write_text(args.out / "trial.json", json.dumps(trial.to_json(), indent=1) + "\n", "--out")
        written = [name for name in TRIAL_FILES if (args.out / name).exists()]
        print(f"assistant: wrote {args.out}/{', '.join(written)}", file=sys.stderr)
    if failure is not None:
        raise reported(failure) if args.json else failure
    return 0


TRIAL_FILES = ("before.png", "heatmap.png", "after.png", "trial.json")
"""What `run --out` may hold, in the order they are made."""


def _record_failure(args: argparse.Namespace, request, error: AssistantError) -> None:
    """A run that stopped before a place (no reachable place, the scene does not fit...) still leaves its
    record: printed with --json (with the error's fields, so it is the error's JSON object too), trial.json in
    --out (the images need a place, so there are none)."""
    from assistant.outputs import make_folder, write_text
    from assistant.pipeline.trial import TRIAL_FORMAT

    if not args.json and args.out is None or isinstance(error, OutputError):
        return
    name = type(error).__name__.removesuffix("Error")
    record = {"format": TRIAL_FORMAT, "text": request.instruction.text, "transcript": request.transcript,
              "subject": request.instruction.subject, "reference": request.instruction.reference,
              "relation": request.instruction.relation.value, "robot": request.robot, "heatmaps": request.heatmaps,
              "scene": request.scene_label, "status": "".join(f"_{c.lower()}" if c.isupper() else c for c in name)[1:],
              "success": False, "likert": None, "error": str(error), "exit_code": error.exit_code,
              "ok": False, "message": str(error)}
    if args.out is not None:
        make_folder(args.out, "--out")
        write_text(args.out / "trial.json", json.dumps(record, indent=1) + "\n", "--out")
    if args.json:
        print_json(record)
        reported(error)


def _eval_placement(args: argparse.Namespace) -> int:
    from assistant.pipeline.evaluate import evaluate_placements
    from assistant.pipeline.run import check_named_weights

    if args.scenes < 1:
        raise UsageError("--scenes must be at least 1")
    check_named_weights(args.heatmaps, args.spatial_weights)
    sensor = sensor_from_args(args)
    with executor_from_args(args) as executor:  # a missing Ray is exit 6 before any task runs
        report = evaluate_placements(args.robot, args.heatmaps, args.scenes, args.first_scene, progress=not args.json,
                                     spatial_weights=args.spatial_weights, sensor=sensor,
                                     scene_knowledge=args.scene_knowledge, task_set=args.task_set,
                                     executor=executor).to_json()
    if args.json:
        print_json(report)
        return 0
    sensor = report["sensor"]
    print(f"{report['robot']} with {report['heatmaps']} heatmaps, {report['scene_knowledge']} scene knowledge, "
          f"{report['task_set']} tasks "
          f"(depth noise {sensor['depth_noise']}, calibration error {sensor['camera_calibration_error']}): "
          f"success {report['success']:.2f}, "
          f"likert {report['likert']:.1f} over {report['trials']} tasks (median {report['median_seconds']:.1f} s)")
    print("| relation | trials | success | likert |\n|---|---|---|---|")
    for relation, row in report["per_relation"].items():
        print(f"| {relation} | {row['trials']} | {row['success']:.2f} | {row['likert']:.1f} |")
    if report["failures"]:
        print("failures: " + ", ".join(f"{k} {v}" for k, v in report["failures"].items()))
    return 0


def _eval_distractors(args: argparse.Namespace) -> int:
    from assistant.pipeline.evaluate_distractors import evaluate_distractors

    if args.scenes < 1:
        raise UsageError("--scenes must be at least 1")
    report = evaluate_distractors(args.heatmaps, args.scenes, args.first_scene, progress=not args.json,
                                  same_colour=args.distractor_colour == "same").to_json()
    if args.json:
        print_json(report)
        return 0
    colour = "same-coloured" if args.distractor_colour == "same" else "differently coloured"
    print(f"{report['heatmaps']} maps over {report['cases']} cases ({report['maps']} maps): mode nearer the "
          f"{colour} distractor than the reference in {100 * report['drawn_to_distractor']:.0f} %")
    print("| relation | drawn to the distractor: mode | mode among the placeable pixels |\n|---|---|---|")

    def percent(rate: float | None) -> str:
        return "-" if rate is None else f"{100 * rate:.0f} %"

    placeable = report["placeable"]
    for relation, rate in report["per_relation"].items():
        print(f"| {relation} | {percent(rate)} | {percent(placeable['per_relation'][relation])} |")
    print(f"| all | {percent(report['drawn_to_distractor'])} | {percent(placeable['drawn_to_distractor'])} |")
    return 0


def _eval_sampling(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from assistant.pipeline.evaluate_sampling import evaluate_sampling
    from assistant.pipeline.run import check_named_weights

    if args.scenes < 1:
        raise UsageError("--scenes must be at least 1")
    check_named_weights(args.heatmaps, args.spatial_weights)
    if args.sharpness <= 0 or args.near_scale <= 0:
        raise UsageError("--sharpness and --near-scale must be positive")
    settings = replace(SamplerSettings(), sharpness=args.sharpness, best_first=not args.draw_order,
                       near_scale=None if args.no_nearness else args.near_scale)
    report = evaluate_sampling(args.heatmaps, args.scenes, args.first_scene, settings, robot=args.robot,
                               spatial_weights=args.spatial_weights, progress=not args.json,
                               scene_knowledge=args.scene_knowledge).to_json()
    if args.json:
        print_json(report)
        return 0
    print(f"{report['heatmaps']} heatmaps over {report['tasks']} tasks: Likert at the first candidate "
          f"{report['likert_first']:.2f}, over the first four {report['likert_fallbacks']:.2f}, relation holds at "
          f"the first {report['holds_first']:.2f}; no candidate {report['no_candidate']}")
    print("| relation | tasks | likert (first) | holds (first) |\n|---|---|---|---|")
    for relation, row in report["per_relation"].items():
        print(f"| {relation} | {row['tasks']} | {row['likert_first']:.2f} | {row['holds_first']:.2f} |")
    return 0


def _bench_plan(args: argparse.Namespace) -> int:
    import numpy as np

    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.motion.benchmark import bench_plan
    from assistant.pipeline.evaluate import placement_task
    from assistant.pipeline.run import RunRequest, run_instruction

    if args.repeats < 0 or args.scenes < 0:
        raise UsageError("--repeats and --scenes must be zero or more")
    motion = bench_plan(args.robot, args.repeats, args.seed).to_json()
    end_to_end = []
    parser = Parser(load_vocabulary())
    for seed in range(args.first_scene, args.first_scene + args.scenes):
        instruction, spec = placement_task(seed)
        started = time.perf_counter()
        instruction = parser.parse(instruction.text)  # from the text, as a user would type it
        try:
            trial = run_instruction(RunRequest(instruction, spec, f"task {seed}", robot=args.robot, heatmaps="oracle",
                                               seed=seed))
        except AssistantError:
            continue
        release = next((i for i, s in enumerate(trial.stages) if s.stage == "release"), None)
        if release is not None:  # text -> release: everything up to and including the release stage
            end_to_end.append(time.perf_counter() - started - sum(s.seconds for s in trial.stages[release + 1:]))
    report = {**motion, "end_to_end_text_to_release_s_median": float(np.median(end_to_end)) if end_to_end else None,
              "end_to_end_tasks": len(end_to_end)}
    if args.json:
        print_json(report)
    else:
        for key, value in report.items():
            print(f"{key:40s} {value}")
    return 0


def _print_summary(record: dict) -> None:
    relation = record["relation"].replace("_", " ")
    verdict = "success" if record["success"] else "failure"
    target = ", ".join(f"{v:.3f}" for v in record["target"]) if record["target"] else "-"
    print(f"{record['subject']} {relation} {record['reference']}: {verdict}, likert {record['likert']} "
          f"(pixel {record['pixel']}, target [{target}] m, {record['heatmaps']} heatmaps, {record['robot']}, "
          f"{record['seconds']:.1f} s)")

