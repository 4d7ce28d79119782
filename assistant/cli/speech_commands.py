"""`assistant parse`, `listen`, `enrol`, `train asr` and `bench asr`: the speech and language front end.

    assistant parse "could you put the duck in the bowl please" --json
    assistant parse --file lines.txt --json          # one JSON object per line
    assistant listen --wav recordings/pos_000.wav --json
    assistant listen --mic --engine auto
    assistant bench asr --json
    assistant enrol --out runs/me                    # read prompts aloud: your own adaptation set
    assistant train asr --recordings recordings/adaptation --out runs/asr_adapted
    assistant bench asr --acoustic-model runs/asr_adapted --json

Exit codes: 0 all understood; 5 something was not understood (please repeat); 2 bad input file;
6 missing engine model or audio device.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from assistant.cli.groups import command_group
from assistant.cli.options import ENGINE_HELP, add_output_options, add_recognizer_options
from assistant.cli.output import print_json
from assistant.errors import AssistantError, UsageError
from assistant.language.errors import NotUnderstoodError
from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.speech.engines import acoustic_model_of, describe_recognizer, make_recognizer, resolve_engine
from assistant.speech.prompts import EnrolmentSettings

NOT_UNDERSTOOD_EXIT = NotUnderstoodError.exit_code


def register(subparsers: argparse._SubParsersAction) -> None:
    parse = subparsers.add_parser("parse", help="turn typed instructions into subject, relation, reference")
    source = parse.add_mutually_exclusive_group(required=True)
    source.add_argument("text", nargs="?", help='e.g. "put the mug to the left of the box"')
    source.add_argument("--file", type=Path, help="a text file with one instruction per line")
    add_output_options(parse, "one JSON object per instruction")
    parse.set_defaults(handler=run_parse)

    listen = subparsers.add_parser("listen", help="recognize spoken instructions from WAV files or the microphone")
    audio = listen.add_mutually_exclusive_group(required=True)
    audio.add_argument("--wav", type=Path, nargs="+", metavar="FILE", help="WAV files (any rate, mono or stereo)")
    audio.add_argument("--mic", action="store_true", help="listen on the default microphone until you stop speaking")
    add_recognizer_options(listen, ENGINE_HELP)
    listen.add_argument("--timeout", type=float, default=8.0, help="--mic: seconds to wait for speech (default 8)")
    _add_wake_argument(listen)
    add_output_options(listen, "one JSON object per utterance")
    listen.set_defaults(handler=run_listen)

    add_asr_bench(command_group(subparsers, "bench", "measure speed and accuracy of a stage"))

    enrol = subparsers.add_parser("enrol", help="read prompted sentences into the microphone: your own adaptation set",
                                  description="Shows sentences to read aloud and records each one (16 kHz WAV + "
                                  "manifest.jsonl in --out); rerun the same command to resume. Then adapt with: "
                                  "assistant train asr --recordings OUT --out MODEL. The model is speaker-specific: "
                                  "it is for the person who enrolled, not a default for others")
    enrol.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the takes and manifest.jsonl")
    enrol_defaults = EnrolmentSettings()
    enrol.add_argument("--sentences", type=int, default=enrol_defaults.sentences,
                       help=f"instruction prompts (default {enrol_defaults.sentences})")
    enrol.add_argument("--negatives", type=int, default=enrol_defaults.negatives,
                       help=f"off-topic prompts, for the rejection threshold (default {enrol_defaults.negatives})")
    enrol.add_argument("--seed", type=int, default=enrol_defaults.seed, help="which prompts (default 0)")
    enrol.add_argument("--timeout", type=float, default=8.0, help="seconds to wait for speech (default 8)")
    add_output_options(enrol, "print what was recorded as JSON", quiet=False)  # its prompts are its work
    enrol.set_defaults(handler=run_enrol)

    train = command_group(subparsers, "train", help="train networks")
    adapt = train.add_parser("asr", help="adapt PocketSphinx's acoustic model to recorded voices (MAP, SphinxTrain)",
                             description="Adapt the acoustic model to the speakers of a recordings folder "
                             "(manifest.jsonl: file, text, subject/reference/relation; rows without a relation "
                             "calibrate the rejection threshold). The model is speaker-specific (its card says so): for the "
                             "voices recorded, not a default for other speakers. Needs SphinxTrain and sphinxbase's tools; "
                             "without them it says what to install.")
    adapt.add_argument("--recordings", type=Path, required=True, metavar="DIR",
                       help="folder with manifest.jsonl, e.g. recordings/adaptation "
                       "(python scripts/make_recordings.py --adaptation)")
    adapt.add_argument("--out", type=Path, required=True, metavar="DIR", help="model directory to write")
    adapt.add_argument("--families", nargs="+", metavar="FAMILY",
                       help="adapt on these families of the manifest only (e.g. espeak festival-ked of "
                       "recordings/voices_adaptation, to test on the family left out with bench asr --hold-out)")
    add_output_options(adapt, "print the model card as JSON")
    adapt.set_defaults(handler=run_train_asr)


def add_asr_bench(bench: argparse._SubParsersAction) -> None:
    asr = bench.add_parser("asr", help="real-time factor, latency and accuracy over recordings/")
    asr.add_argument("--recordings", type=Path, default=None, help="folder with manifest.jsonl (default: recordings/)")
    add_recognizer_options(asr, ENGINE_HELP)
    asr.add_argument("--scene-objects", type=int, metavar="N",
                     help="hear each file in a simulated scene: the subject held, the reference among N objects on "
                     "the table (as `run --wav` and study replays listen); default: every object")
    asr.add_argument("--referring", action="store_true",
                     help="--scene-objects: the scene's grammar holds the words that tell look-alikes apart "
                     "('the red mug'), as a scene with two objects of one type is heard")
    asr.add_argument("--hold-out", nargs="+", metavar="FAMILY",
                     help="leave-one-family-out: decode the voice corpus once (default --recordings "
                     "recordings/voices, python scripts/make_voice_corpus.py), then for each FAMILY calibrate "
                     "the rejection thresholds on the other families and report FAMILY; 'each' holds out every "
                     "family in turn")
    asr.add_argument("--no-runner-up", action="store_true",
                     help="--hold-out: calibrate with the runner-up check off, as shipped (no runner-up decodes)")
    asr.add_argument("--verify", nargs="+", choices=("speech", "objects"), default=(),
                     help="--hold-out: also calibrate verification against a flat phone loop (off as shipped): "
                     "'speech', the words' acoustic score against the phone loop's on the same frames; "
                     "'objects', each object word's; the runner-up check is then off")
    _add_wake_argument(asr)
    add_output_options(asr, "print the summary as one JSON object")
    asr.set_defaults(handler=run_bench_asr)


def _add_wake_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wake", metavar="WORD",
                        help="act only on instructions that start with this address (e.g. robot: "
                        "'robot put the mug in the box'); PocketSphinx only")


# --- parse -----------------------------------------------------------------------------------


def run_parse(args: argparse.Namespace) -> int:
    parser = Parser(load_vocabulary())
    if args.file is not None:
        try:
            lines = [line for line in args.file.read_text(encoding="utf-8").splitlines() if line.strip()]
        except (OSError, UnicodeDecodeError) as error:
            raise UsageError(f"cannot read {args.file}: {error}") from None
    else:
        lines = [args.text]
    failures = 0
    for line in lines:
        try:
            instruction = parser.parse(line)
        except NotUnderstoodError as error:
            if len(lines) == 1 and not args.json:
                raise
            failures += 1
            _report({"text": line, "ok": False, "error": str(error)}, args.json)
            continue
        _report({**instruction.to_json(), "ok": True, "error": None}, args.json)
    return NOT_UNDERSTOOD_EXIT if failures else 0


def _report(result: dict, as_json: bool) -> None:
    if as_json:
        print_json(result)
    elif result["ok"]:
        print(f"{result['subject']} -> {result['relation']} -> {result['reference']}")
    else:
        print(f"not understood: {result.get('text') or result.get('transcript', '')!r}: {result['error']}")


# --- listen ----------------------------------------------------------------------------------


def _heard_json(heard, source: str) -> dict:
    r = heard.recognition
    i = heard.instruction
    return {
        "source": source,
        "transcript": r.transcript if r else "",
        "subject": i.subject if i else None,
        "reference": i.reference if i else None,
        "relation": i.relation.value if i else None,
        "ok": heard.ok,
        "error": str(heard.error) if heard.error else None,
        "engine": r.engine if r else None,
        "confidence": r.confidence if r else None,
        "unsure": heard.unsure is not None,  # in the confirm band: a session would ask it back, `listen` refuses it
        "seconds": round(heard.seconds, 4),
    }


def run_listen(args: argparse.Namespace) -> int:
    from assistant.speech.audio import read_wav
    from assistant.speech.understanding import understand

    vocabulary = load_vocabulary()
    if args.mic:
        from assistant.speech.microphone import check_microphone, record_utterance

        check_microphone()  # before the recognizer loads: a missing device is said at once
        sources = [("microphone", lambda: record_utterance(timeout_seconds=args.timeout))]
    elif len(args.wav) == 1:  # one file: a bad one is the command's error, said before the recognizer loads
        audio = read_wav(args.wav[0])
        sources = [(str(args.wav[0]), lambda: audio)]
    else:
        sources = [(str(path), lambda path=path: read_wav(path)) for path in args.wav]
    recognizer = _recognizer(args, vocabulary)
    print(f"assistant: engine: {describe_recognizer(recognizer)}", file=sys.stderr)
    parser = Parser(vocabulary)
    failures = 0
    if args.mic:
        print("assistant: listening... (speak now)", file=sys.stderr)
    for name, load in sources:
        try:
            audio = load()
        except AssistantError as error:
            if len(sources) == 1:
                raise
            failures += 1
            _report({"source": name, "transcript": "", "ok": False, "error": str(error)}, args.json)
            continue
        heard = understand(audio, recognizer, parser)
        failures += not heard.ok
        if len(sources) == 1 and not args.json and heard.error is not None:
            raise heard.error
        _report(_heard_json(heard, name), args.json)
    return NOT_UNDERSTOOD_EXIT if failures else 0


# --- enrol -----------------------------------------------------------------------------------


def run_enrol(args: argparse.Namespace) -> int:
    from assistant.speech.enrolment import enrol
    from assistant.speech.errors import MicrophoneUnavailableError
    from assistant.speech.microphone import input_devices, record_utterance

    if not input_devices(instead=""):  # before any file is written: no microphone, no enrolment
        raise MicrophoneUnavailableError("no audio input device found (PortAudio sees none); plug in a microphone")

    def show(index: int, total: int, prompt) -> None:
        print(f"[{index + 1}/{total}] please say: {prompt.text}", file=sys.stderr)

    result = enrol(args.out, load_vocabulary(), EnrolmentSettings(args.sentences, args.negatives, args.seed),
                   record=lambda: record_utterance(timeout_seconds=args.timeout), show=show)
    print(f"assistant: {result.recorded_before + result.recorded_now} of {result.total} prompts recorded in "
          f"{result.manifest}; next: assistant train asr --recordings {args.out} --out {args.out}/model",
          file=sys.stderr)
    if args.json:
        print_json({"manifest": str(result.manifest), "total": result.total, "recorded_before": result.recorded_before,
                    "recorded_now": result.recorded_now})
    return 0


# --- train asr -------------------------------------------------------------------------------


def run_train_asr(args: argparse.Namespace) -> int:
    from assistant.speech.adaptation import adapt_acoustic_model, card_json, find_tools
    from assistant.speech.manifest import load_manifest

    recordings = load_manifest(args.recordings)
    source = f"assistant train asr --recordings {args.recordings} --out {args.out}"
    if args.families:
        present = sorted({r.family for r in recordings if r.family is not None})
        unknown = [f for f in args.families if f not in present]
        if unknown:
            raise UsageError(f"--families: {', '.join(unknown)} not in {args.recordings}/manifest.jsonl "
                             f"(its families: {', '.join(present) or 'none'})")
        recordings = [r for r in recordings if r.family in args.families]
        source += " --families " + " ".join(args.families)
    tools = find_tools()  # before reading a thousand audio files: say what to install first
    model = adapt_acoustic_model(recordings, args.out, load_vocabulary(), source=source, tools=tools,
                                 report=lambda message: print(f"assistant: {message}", file=sys.stderr))
    if args.json:
        print_json(card_json(model))
    else:
        print(f"assistant: wrote {model.describe()}; use it with --acoustic-model {args.out}", file=sys.stderr)
    return 0


# --- bench asr -------------------------------------------------------------------------------


def _recognizer(args: argparse.Namespace, vocabulary, **thresholds):
    """The engine the flags name, with --wake; `thresholds` replace the PocketSphinx settings."""
    from dataclasses import replace

    from assistant.speech.pocketsphinx_engine import PocketSphinxRecognizer

    recognizer = make_recognizer(args.engine, vocabulary, args.vosk_model, acoustic_model=args.acoustic_model,
                                 wake=getattr(args, "wake", None))
    if not thresholds:
        return recognizer
    if not isinstance(recognizer, PocketSphinxRecognizer):
        raise UsageError(f"these settings are PocketSphinx's, not {recognizer.name}'s (use --engine pocketsphinx)")
    return PocketSphinxRecognizer(vocabulary, replace(recognizer.config, **thresholds))


def run_bench_asr(args: argparse.Namespace) -> int:
    from assistant.speech.evaluation import evaluate
    from assistant.speech.manifest import default_recordings_dir, load_manifest

    vocabulary = load_vocabulary()
    if args.scene_objects is not None and not 1 <= args.scene_objects < len(vocabulary.objects):
        raise UsageError(f"--scene-objects must be 1..{len(vocabulary.objects) - 1}")
    if args.no_runner_up and not args.hold_out:
        raise UsageError("--no-runner-up is a --hold-out calibration choice: add --hold-out FAMILY|each")
    if args.verify and not args.hold_out:
        raise UsageError("--verify is a --hold-out calibration choice: add --hold-out FAMILY|each")
    if args.referring and args.scene_objects is None:
        raise UsageError("--referring hears each file in a scene's grammar: add --scene-objects N")
    if args.hold_out:
        return _bench_hold_out(args, vocabulary, load_manifest(args.recordings or default_recordings_dir() / "voices"))
    recognizer = _recognizer(args, vocabulary)
    recordings = load_manifest(args.recordings)
    evaluation = evaluate(recordings, recognizer, Parser(vocabulary), table_size=args.scene_objects,
                          referring=args.referring)
    model = acoustic_model_of(recognizer)
    summary = {"engine": recognizer.name, "acoustic_model": None if model is None else str(model),
               "scene_objects": args.scene_objects, "referring": args.referring, **evaluation.summary()}
    if args.json:
        print_json(summary)
    else:
        width = max(len(k) for k in summary)
        for key, value in summary.items():
            print(f"{key:<{width}}  {value}")
    return 0


def _bench_hold_out(args: argparse.Namespace, vocabulary, recordings) -> int:
    from assistant.speech.evaluation import evaluate
    from assistant.speech.pocketsphinx_engine import REFERRING_THRESHOLDS
    from assistant.speech.thresholds import Thresholds
    from assistant.speech.holdout import (
        CONFIDENCES, MEASURING, OBJECT_MARGINS, RUNNER_UP_MARGINS, SPEECH_MARGINS, VERIFYING, WHISPER_CONFIDENCES,
        WHISPER_OBJECT_MARGINS, WHISPER_RUNNER_UP_MARGINS, decode_rows, hold_out, shipped)

    families = sorted({r.family for r in recordings if r.family})
    wanted = families if args.hold_out == ["each"] else args.hold_out
    unknown = [f for f in wanted if f not in families]
    if unknown or len(families) < 2:
        where = args.recordings or "recordings/voices"
        raise UsageError(f"--hold-out {' '.join(unknown or wanted) or 'each'}: {where} has the families "
                         f"{', '.join(families) or 'none'}; hold out one of them or 'each' "
                         "(regenerate with: python scripts/make_voice_corpus.py)")
    if resolve_engine(args.engine, args.vosk_model, acoustic_model=args.acoustic_model) == "whisper":
        from assistant.speech.whisper_engine import WHISPER_THRESHOLDS

        if args.verify or args.no_runner_up:
            raise UsageError("--verify and --no-runner-up are PocketSphinx checks; the whisper engine has its own "
                             "(drop them, or use --engine pocketsphinx)")
        recognizer = _recognizer(args, vocabulary)
        margins, speech_margins, object_margins = WHISPER_RUNNER_UP_MARGINS, (-math.inf,), WHISPER_OBJECT_MARGINS
        confidences, shipped_thresholds = WHISPER_CONFIDENCES, WHISPER_THRESHOLDS
    else:  # pocketsphinx (vosk has no hold-out calibration: the settings below refuse it)
        runner_up = not (args.no_runner_up or args.verify)
        margins = RUNNER_UP_MARGINS if runner_up else (0.0,)
        speech_margins = SPEECH_MARGINS if "speech" in args.verify else (-math.inf,)
        object_margins = OBJECT_MARGINS if "objects" in args.verify else (-math.inf,)
        confidences, shipped_thresholds = CONFIDENCES, REFERRING_THRESHOLDS if args.referring else Thresholds()
        recognizer = _recognizer(args, vocabulary, min_confidence=MEASURING.min_confidence,
                                 referring_thresholds=None, max_inner_pause_seconds=MEASURING.max_inner_pause_seconds,
                                 min_runner_up_margin=MEASURING.min_runner_up_margin if runner_up else 0.0,
                                 **(VERIFYING if args.verify else {}))
    parser = Parser(vocabulary)
    evaluation = evaluate(recordings, recognizer, parser, table_size=args.scene_objects, referring=args.referring)
    outcomes = list(evaluation.outcomes)
    model = acoustic_model_of(recognizer)
    summary = {"engine": recognizer.name, "acoustic_model": None if model is None else str(model),
               "scene_objects": args.scene_objects, "referring": args.referring,
               "wake": args.wake, "families": families,
               "runner_up_margins": list(margins), "verify": sorted(args.verify),
               "results": [hold_out(outcomes, family, parser, margins, speech_margins, object_margins, confidences)
                           for family in wanted],
               "shipped": shipped(outcomes, parser, shipped_thresholds, margins=margins,
                                  speech_margins=speech_margins, object_margins=object_margins,
                                  confidences=confidences),
               "decodes": decode_rows(outcomes)}
    if args.json:
        print_json(summary)
    else:
        for result in summary["results"]:
            f = result["held_out_figures"]
            print(f"held out {result['held_out']} (calibrated on {', '.join(result['calibrated_on'])}: "
                  f"{result['thresholds']}): right {f['accepted_right']}/{f['positives']}, wrong "
                  f"{f['accepted_wrong']}, asked back and confirmed {f['confirmed']}, asked back wrong "
                  f"{f['asked_wrong']}, refused {f['refused']} ({f['refused_ambiguous']} ambiguous), "
                  f"decoded full {f['full_accuracy_decoded']:.1%}, negatives refused "
                  f"{f['negatives_refused']}/{f['negatives']} ({f['negatives_asked']} asked back), RTF {f['median_rtf']:.3f}, latency "
                  f"{f['median_latency_s']:.2f} s (max {f['max_latency_s']:.2f})")
    return 0
