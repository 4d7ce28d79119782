"""Options every command spells the same way, and the two tools that keep building the parser cheap.

The vocabulary (one meaning per flag, docs/cli.md):

    --json              stdout carries JSON only, one object per line; an error is {"ok": false, ...}
    --quiet             nothing on stderr but errors: no progress bars, no notes
    --seed N            the seed of the command's random draws
    --scene-seed N      one generated scene (the scene `scene show --scene-seed N` draws)
    --scenes N          how many generated scenes (tasks, cases) a command goes through
    --first-scene K     the first of them: scenes K .. K+N-1
    --limit N           only the first N items of the input (pairs, images, examples)
    --repeats N         how many times a measurement is repeated
    --out DIR           the folder a command writes into; --out-file FILE, --figure FILE for one file
    --spatial-weights   a Spatial-RelNet weights file; --relnet-weights a RelNet one (default: shipped)

`lazy_choices` gives an option its choices when they are first needed, so that a module holding
them (and torch, OpenCV or PyBullet beside them) is imported only by the command that uses it,
not by `assistant --help`. `renamed` keeps an old flag name working, hidden, with a note.
"""

from __future__ import annotations

import argparse
import copy
import importlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any


def add_output_options(parser: argparse.ArgumentParser, json_help: str = "print the result as JSON",
                       quiet: bool = True) -> None:
    """`--json` (and `--quiet`, unless the command's prompts are its work) with their one meaning."""
    parser.add_argument("--json", action="store_true", help=f"{json_help}; an error is a JSON object too "
                        "({\"ok\": false, \"message\": ..., \"exit_code\": N})")
    if quiet:
        parser.add_argument("--quiet", action="store_true",
                            help="nothing on stderr but errors (no progress bars, no notes)")


def add_robot_option(parser: argparse.ArgumentParser, help: str = "robot profile") -> argparse.Action:
    """`--robot NAME`: one of the profiles in robots/ (default the package's default robot)."""
    from assistant.motion.profile_files import DEFAULT_ROBOT, PROFILES

    return parser.add_argument("--robot", default=DEFAULT_ROBOT, choices=sorted(PROFILES),
                               help=f"{help} (default {DEFAULT_ROBOT})")


def add_heatmaps_option(parser: argparse.ArgumentParser, default: str = "auto", help: str = "placement maps"
                        ) -> argparse.Action:
    """`--heatmaps KIND`: which placement maps (`assistant.pipeline.run.HEATMAP_CHOICES`)."""
    return lazy_choices(parser.add_argument("--heatmaps", default=default, help=f"{help} (default {default})"),
                        "assistant.pipeline.run", "HEATMAP_CHOICES")


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """`--scene FILE` or `--scene-seed N`, one of them: the world a command acts in (default: the default scene)."""
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument("--scene", type=Path, help="scene file (JSON, see `assistant scene show --help`)")
    scene.add_argument("--scene-seed", type=int, metavar="N",
                       help="a generated scene (the one `assistant scene show --scene-seed N` draws)")


def scene_from_args(args: argparse.Namespace, seed_label: str = "seed") -> tuple[Any, str]:
    """The scene `add_scene_options` asked for, with its label: the file, generated scene N, or the default one."""
    if args.scene is not None:
        from assistant.scene.scene_file import load_scene

        return load_scene(args.scene), str(args.scene)
    if args.scene_seed is not None:
        from assistant.scene.generator import scene_from_seed

        return scene_from_seed(args.scene_seed), f"{seed_label} {args.scene_seed}"
    from assistant.pipeline.run import default_scene

    return default_scene(), "default"


def add_spatial_weights_option(parser: argparse.ArgumentParser) -> argparse.Action:
    """`--spatial-weights FILE`: the Spatial-RelNet the model maps come from (default: the shipped one)."""
    return parser.add_argument("--spatial-weights", type=Path, metavar="FILE",
                               help="Spatial-RelNet weights for --heatmaps model/auto (default: the shipped ones)")


ENGINE_HELP = ("recognizer (auto: vosk when a model is given, pocketsphinx with an adapted --acoustic-model, "
               "else whisper)")


ENGINE_HELP_NO_ADAPTED = "--speech audio: recognizer (auto: whisper when its weights are installed, else pocketsphinx)"


def add_engine_option(parser: argparse.ArgumentParser, engine_help: str = ENGINE_HELP) -> None:
    """`--engine NAME`: which recognizer hears the audio input (`assistant.speech.engines.ENGINES`)."""
    lazy_choices(parser.add_argument("--engine", default="auto", help=engine_help),
                 "assistant.speech.engines", "ENGINES")


def add_recognizer_options(parser: argparse.ArgumentParser,
                           engine_help: str = "speech engine for --wav/--mic") -> None:
    """`--engine`, `--vosk-model DIR`, `--acoustic-model DIR`: which recognizer hears the audio input."""
    add_engine_option(parser, engine_help)
    parser.add_argument("--vosk-model", type=Path, metavar="DIR", help="Vosk model directory (or $VOSK_MODEL_PATH)")
    parser.add_argument("--acoustic-model", type=Path, metavar="DIR",
                        help="adapted PocketSphinx model from `assistant train asr` (or $ASSISTANT_ACOUSTIC_MODEL)")


def add_first_scene_option(parser: argparse.ArgumentParser, default: int) -> argparse.Action:
    """`--first-scene K`: the command's tasks are K .. K+N-1 for `--scenes N` (`--first-seed`, the old name, still
    works)."""
    action = parser.add_argument("--first-scene", type=int, default=default, metavar="K",
                                 help=f"the first task: tasks K .. K+N-1 for --scenes N (default {default})")
    renamed(parser, "--first-seed", action)
    return action


class LazyChoices(Sequence):
    """The values an option accepts, read from `module.attribute` on first use (membership, listing)."""

    def __init__(self, module: str, attribute: str, convert: Callable[[Any], Sequence[str]] = tuple) -> None:
        self._where = (module, attribute)
        self._convert = convert
        self._values: Sequence[str] | None = None

    def _load(self) -> Sequence[str]:
        if self._values is None:
            module, attribute = self._where
            self._values = tuple(self._convert(getattr(importlib.import_module(module), attribute)))
        return self._values

    def __getitem__(self, index):  # type: ignore[override]
        return self._load()[index]

    def __len__(self) -> int:
        return len(self._load())

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __contains__(self, value: object) -> bool:
        return value in self._load()


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, leaving lazy choices unread unless a help text asks for `%(choices)s`."""

    def _expand_help(self, action: argparse.Action) -> str:
        if isinstance(action.choices, LazyChoices) and "%(choices)" not in (action.help or ""):
            action = copy.copy(action)
            action.choices = None
        return super()._expand_help(action)


def lazy_choices(action: argparse.Action, module: str, attribute: str,
                 convert: Callable[[Any], Sequence[str]] = tuple) -> argparse.Action:
    """Give an added option the choices `module.attribute` (an enum's values: `convert=enum_values`).

    Set after `add_argument`, which would otherwise list the choices (and so import the module)
    while the parser is built. A value given is checked against them (and a wrong one answered
    with the list); the help shows a metavar, its text names the choices, so that `--help` too
    imports nothing.
    """
    action.choices = LazyChoices(module, attribute, convert)
    if action.metavar is None:
        action.metavar = action.dest.upper()
    return action


def enum_values(enum: Any) -> list[str]:
    return [member.value for member in enum]


RENAMED_NOTES = "_renamed_notes"
"""Where parsing leaves the notes about old flag names, for `main` to print unless `--quiet`."""


class _Renamed(argparse.Action):
    """An old flag name: stores into the new option's destination and says the new name."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", append: bool = False,
                 **kwargs: Any) -> None:
        self.new, self.append = new, append
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        notes = getattr(namespace, RENAMED_NOTES, None) or []
        setattr(namespace, RENAMED_NOTES, [*notes, f"{option_string} is now {self.new}; the old name will go"])
        if self.append:  # a repeatable option: each use adds one value
            values = [*(getattr(namespace, self.dest, None) or []), values]
        setattr(namespace, self.dest, values)


def add_required_renamed(parser: argparse.ArgumentParser, old: str, *flags: str, **kwargs: Any) -> argparse.Action:
    """A required option that replaces `old`: either spelling satisfies it (argparse would otherwise ask for the
    new one when the old one is given)."""
    group = parser.add_mutually_exclusive_group(required=True)
    action = group.add_argument(*flags, **kwargs)
    renamed(group, old, action)
    return action


def renamed(parser: argparse.ArgumentParser | argparse._ActionsContainer, old: str, new: argparse.Action) -> None:
    """Accept `old` (hidden from --help) as a deprecated spelling of the already added option `new`."""
    parser.add_argument(old, dest=new.dest, action=_Renamed, new=new.option_strings[0], type=new.type,
                        nargs=new.nargs, metavar=new.metavar, append=isinstance(new, argparse._AppendAction),
                        default=argparse.SUPPRESS, help=argparse.SUPPRESS)


def add_voice_option(parser: argparse.ArgumentParser) -> None:
    """--voice FAMILY: the synthesizer family that says the instructions, with --speech audio."""
    lazy_choices(parser.add_argument("--voice", default="espeak", metavar="FAMILY",
                                     help="--speech audio: the synthesizer family that speaks (default espeak; "
                                     "festival-ked, festival-slt: voices the speech settings were not tuned on)"),
                 "assistant.speech.synthesis", "FAMILIES")


def check_voice_option(args: argparse.Namespace) -> None:
    """A --voice other than the default says the instructions aloud: it needs --speech audio."""
    from assistant.errors import UsageError

    if args.voice != "espeak" and args.speech != "audio":
        raise UsageError(f"--voice {args.voice} says the instructions aloud: add --speech audio")
