"""`assistant session`: talk to the assistant for a while, in one world; `eval chains` and `bench session`.

    assistant session                                    # type instructions, one a line (Ctrl-D ends)
    assistant session --script my_session.txt --json --out runs/s1  # one utterance a line
    assistant session --mic --speak --confirm
    assistant eval chains --chains 10 --length 5 --robot panda --json
    assistant bench session --steps 6
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from assistant.cli.executor_options import add_executor_options, executor_from_args
from assistant.cli.groups import command_group
from assistant.cli.options import (add_first_scene_option, add_heatmaps_option, add_output_options,
                                   add_recognizer_options, add_robot_option, add_scene_options,
                                   add_spatial_weights_option, renamed, scene_from_args)
from assistant.cli.output import print_json
from assistant.cli.run_commands import HEATMAP_HELP
from assistant.cli.sensor_options import add_scene_knowledge_option, add_sensor_arguments, sensor_from_args
from assistant.errors import AssistantError, UsageError

LOG_NAME = "session.jsonl"
"""The session log's name in --out (`assistant.session.log.LOG_NAME`, not imported: building the parser stays cheap)."""


class SessionStopped(AssistantError):
    """The session was stopped from outside (SIGTERM); the log says which step was cut."""

    exit_code = 143


def register(subparsers: argparse._SubParsersAction) -> None:
    session = subparsers.add_parser(
        "session", help="talk to the assistant: one world, one instruction after another (undo, again, stop)",
        description="One persistent world and one loaded model. Instructions come from standard input (one a "
        "line), --script FILE, --wav FILES (played as a microphone would hear them) or --mic (continuous). "
        "Say 'undo', 'again', 'stop' or 'cancel' at any time; with --confirm, answer 'yes' or 'no'. A subject "
        "standing in the scene is picked up first. See docs/session.md.")
    source = session.add_mutually_exclusive_group()
    source.add_argument("--script", type=Path, metavar="FILE", help="one utterance a line ('#' lines are comments)")
    source.add_argument("--wav", type=Path, nargs="+", metavar="FILE",
                        help="recorded utterances, played one after another as the microphone would hear them")
    source.add_argument("--mic", action="store_true", help="listen on the microphone, utterance after utterance")
    add_scene_options(session)
    add_robot_option(session)
    add_heatmaps_option(session, help=HEATMAP_HELP)
    add_spatial_weights_option(session)
    session.add_argument("--seed", type=int, default=0,
                         help="seed of the first step's draw and sensor noise; step k uses seed + k (default 0)")
    add_sensor_arguments(session)
    add_scene_knowledge_option(session)
    session.add_argument("--out", type=Path, help=f"write step_NNN/ images and the session log ({LOG_NAME}) here")
    session.add_argument("--confirm", action="store_true", help="say what it will do and wait for yes or no")
    session.add_argument("--speak", action="store_true", help="also speak the replies (espeak-ng)")
    add_recognizer_options(session)
    add_output_options(session, "print one JSON line per step (the replies go there, not to stdout as text)")
    session.set_defaults(handler=_session)

    evaluate = command_group(subparsers, "eval", "evaluate networks and the whole pipeline")
    chains = evaluate.add_parser(
        "chains", help="chains of instructions in one session (success after 1..N steps, average length)",
        description="Seeded generated scenes; each chain draws its instructions from what the table holds and "
        "picks every subject from the table. Success after k steps and the average chain length, as CALVIN "
        "reports them; pick success with grasp failures by cause. See docs/session.md.")
    chains.add_argument("--chains", type=int, default=50, help="number of chains, one generated scene each (default 50)")
    chains.add_argument("--length", type=int, default=5, help="instructions per chain (default 5)")
    add_robot_option(chains)
    renamed(chains, "--condition", chains.add_argument(
        "--speech", default="text", choices=("text", "audio"),
        help="text: typed; audio: said by espeak-ng and heard by PocketSphinx (default text; as in eval referring "
        "and study replay)"))
    add_heatmaps_option(chains, help=HEATMAP_HELP)
    add_first_scene_option(chains, 0)
    add_executor_options(chains, "chain")
    add_output_options(chains, "print the report as JSON")
    chains.set_defaults(handler=_eval_chains)

    bench = command_group(subparsers, "bench", "measure speed and accuracy of a stage")
    warm = bench.add_parser("session", help="warm response in a session: end of a typed instruction to the "
                            "first arm motion (median)")
    add_robot_option(warm)
    warm.add_argument("--steps", type=int, default=6, help="typed instructions timed, after one warm-up (default 6)")
    add_heatmaps_option(warm, help=HEATMAP_HELP)
    add_output_options(warm, "print the report as JSON")
    warm.set_defaults(handler=_bench_session)


def _utterances(args: argparse.Namespace):
    """The utterance source the options ask for (the microphone is opened here: a missing one fails first)."""
    from assistant.session.sources import AudioUtterances, MicrophoneStream, TextSource, WavPlayback

    if args.mic:
        return AudioUtterances(MicrophoneStream(), "microphone")
    if args.wav:
        for path in args.wav:
            if not path.is_file():
                raise UsageError(f"--wav {path}: no such file")
        return AudioUtterances(WavPlayback(args.wav), "wav playback")
    if args.script is not None:
        try:
            lines = args.script.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as error:
            raise UsageError(f"--script {args.script}: cannot read it ({error}); give a text file, one "
                             "utterance a line") from None
        return TextSource(lines, str(args.script))
    return TextSource(sys.stdin, "standard input")


def _session(args: argparse.Namespace) -> int:
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.outputs import check_output_folder, make_folder
    from assistant.pipeline.run import Workspace, check_named_weights, make_provider
    from assistant.session.barge_in import BargeIn
    from assistant.session.log import SessionLog, read_log
    from assistant.session.loop import converse
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import AudioUtterances, TextSource
    from assistant.session.speaker import Speaker
    from assistant.speech.engines import describe_recognizer, make_recognizer

    if args.out is not None:
        check_output_folder(args.out, "--out")
    check_named_weights(args.heatmaps, args.spatial_weights)
    sensor = sensor_from_args(args)
    speaker = None
    if args.speak:
        if args.out is not None:
            make_folder(args.out, "--out")
        speaker = Speaker.open(args.out)
        for note in speaker.notes:
            print(f"assistant: note: {note}", file=sys.stderr)
    utterances = _utterances(args)  # before the world loads: "no microphone" costs a second
    spec, label = scene_from_args(args, "scene seed")
    vocabulary = load_vocabulary()
    parser = Parser(vocabulary)
    recognizer = None
    listener = None
    if isinstance(utterances, AudioUtterances):
        recognizer = make_recognizer(args.engine, vocabulary, args.vosk_model, acoustic_model=args.acoustic_model)
        print(f"assistant: engine: {describe_recognizer(recognizer)}", file=sys.stderr)
        if args.mic:  # listening goes on while the arm moves: "stop" halts it (--wav files are turns)
            listener = BargeIn(utterances, recognizer, parser)
            recognizer = listener.recognizer
    log = None
    if args.out is not None:
        make_folder(args.out, "--out")
        earlier = args.out / LOG_NAME
        if earlier.exists():
            cut = read_log(earlier).describe_cut()
            if cut:
                print(f"assistant: note: the last session in {earlier} stopped early: {cut}", file=sys.stderr)
    settings = SessionSettings(robot=args.robot, heatmaps=args.heatmaps, spatial_weights=args.spatial_weights,
                               seed=args.seed, sensor=sensor, scene_knowledge=args.scene_knowledge,
                               confirm=args.confirm, out=args.out)

    def reply(text: str) -> None:
        if not args.json:
            print(f"assistant: {text}", flush=True)
        if speaker is not None:
            speaker.say(text)

    def stopped(signum, _frame):
        raise SessionStopped(f"stopped by signal {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, stopped)
    with Workspace(spec, label, args.robot) as workspace:
        provider, notes = make_provider(args.heatmaps, workspace.world, args.spatial_weights)
        for note in notes:
            print(f"assistant: note: {note}", file=sys.stderr)
        if listener is not None:  # someone watches and may say "stop": the arm moves at its own speed
            workspace.world.realtime = True
        session = Session(workspace, settings, provider, parser, recognizer, reply,
                          halt=listener.halt_requested if listener is not None else None)
        if args.out is not None:
            log = SessionLog.create(args.out / LOG_NAME, {"scene": label, "robot": args.robot, "heatmaps": args.heatmaps,
                                                         "confirm": args.confirm, "objects": session.table()})
        interactive = isinstance(utterances, TextSource) and args.script is None and sys.stdin.isatty()
        print(f"assistant: ready ({label} scene, {args.robot}); "
              + ("type an instruction, Ctrl-D ends" if interactive else "listening" if recognizer else "reading"),
              file=sys.stderr)
        steps = 0
        try:
            for record in converse(session, listener if listener is not None else utterances, log):
                steps += 1
                if args.json:
                    print(json.dumps(record, separators=(",", ":")), flush=True)
        except (KeyboardInterrupt, SessionStopped) as error:
            current = session.step if session.step > steps else None  # begun, not ended
            reason = "interrupted (Ctrl-C)" if isinstance(error, KeyboardInterrupt) else str(error)
            if log is not None:
                log.cut(current, reason)
                log.close(reason)
            where = f"; step {current} was cut" if current is not None else ""
            print(f"assistant: session {reason}{where}" + (f"; the log is {log.path}" if log else ""), file=sys.stderr)
            return 130 if isinstance(error, KeyboardInterrupt) else SessionStopped.exit_code
        except AssistantError as error:  # e.g. the microphone went away while listening: the log says so
            if log is not None:
                log.close(str(error))
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
            if listener is not None:
                listener.close()
        if log is not None:
            log.close("end of input")
    print(f"assistant: session ended after {steps} steps" + (f"; log: {args.out / LOG_NAME}" if args.out else ""),
          file=sys.stderr)
    return 0


def _eval_chains(args: argparse.Namespace) -> int:
    from assistant.session.chains import evaluate_chains

    if args.chains < 1 or args.length < 1:
        raise UsageError("--chains and --length must be at least 1")
    with executor_from_args(args) as executor:  # a missing Ray is exit 6 before any chain runs
        condition = "speech" if args.speech in ("audio", "speech") else "text"  # "speech": --condition's spelling
        report = evaluate_chains(args.chains, args.length, args.robot, condition, args.first_scene,
                                 args.heatmaps, progress=not args.quiet, executor=executor).to_json()
    if args.json:
        print_json(report)
        return 0
    after = ", ".join(f"{k + 1}: {v:.2f}" for k, v in enumerate(report["success_after"]))
    print(f"{report['robot']}, {report['condition']}, {report['chains']} chains of {report['length']}: success after "
          f"{after}; average length {report['average_length']:.2f}")
    pick = report["pick_success"]
    print(f"picks {report['picks']}, success {'-' if pick is None else f'{pick:.2f}'}"
          + (f"; failures: {report['pick_failures']}" if report["pick_failures"] else ""))
    if report["confirmations"]:
        print(f"instructions asked back (the recognizer was unsure): {report['confirmations']}, "
              f"{report['confirmations_declined']} of them wrong (the user said no)")
    if report["step_failures"]:
        print("chains ended by: " + ", ".join(f"{k} {v}" for k, v in sorted(report["step_failures"].items())))
    if report["skipped_scenes"]:
        print(f"scenes skipped (no first instruction: nothing the gripper can take in view): "
              f"{', '.join(map(str, report['skipped_scenes']))}")
    return 0


BENCH_INSTRUCTIONS = ("put the can to the right of the book", "undo", "put the can on top of the box", "undo",
                      "put the can in front of the plate", "undo")


def _bench_session(args: argparse.Namespace) -> int:
    import numpy as np

    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import Utterance

    if args.steps < 1:
        raise UsageError("--steps must be at least 1")
    spec = default_scene()
    parser = Parser(load_vocabulary())
    responses: list[float] = []
    statuses: list[str] = []
    with Workspace(spec, "default", args.robot) as workspace:
        provider, _ = make_provider(args.heatmaps, workspace.world)
        session = Session(workspace, SessionSettings(robot=args.robot, heatmaps=args.heatmaps), provider, parser)
        session.handle(Utterance("put the can on top of the plate", None, "warm-up", time.perf_counter()))
        session.handle(Utterance("undo", None, "warm-up", time.perf_counter()))
        for i in range(args.steps):
            text = BENCH_INSTRUCTIONS[i % len(BENCH_INSTRUCTIONS)]
            record = session.handle(Utterance(text, None, "typed", time.perf_counter()))
            statuses.append(f"{text}: {record['status']}")
            if record.get("response_seconds") is not None:
                responses.append(record["response_seconds"])
    report = {"robot": args.robot, "heatmaps": args.heatmaps, "steps": args.steps, "timed": len(responses),
              "response_s_median": round(float(np.median(responses)), 3) if responses else None,
              "response_s": responses, "goal_s": 0.5, "load_average": round(os.getloadavg()[0], 2),
              "cpus": os.cpu_count(), "steps_status": statuses}
    if args.json:
        print_json(report)
    else:
        for key, value in report.items():
            print(f"{key:20s} {value}")
    return 0
