"""One command-line grammar: the shared flags on every command, errors as JSON under --json, old flag names
as notes, and a parser that imports no heavy library."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from assistant.cli import build_parser

CLI_DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
HEAVY = ("torch", "cv2", "pybullet", "pinocchio", "ompl", "scipy", "pocketsphinx", "vosk", "matplotlib")


def leaf_commands(parser: argparse.ArgumentParser | None = None, prefix: tuple[str, ...] = ()):
    """(command words, parser) for every command that runs (no sub-commands of its own)."""
    parser = parser or build_parser()
    groups = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not groups:
        yield prefix, parser
    for group in groups:
        for name, sub in group.choices.items():
            yield from leaf_commands(sub, (*prefix, name))


def flags(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions if a.help != argparse.SUPPRESS for s in a.option_strings}


@pytest.mark.parametrize("argv", [["--help"], ["eval", "--help"], ["bench", "--help"], ["train", "--help"],
                                  ["study", "--help"], ["run", "--help"], ["hallucinate", "--help"]])
def test_help_imports_no_heavy_library(argv):
    """`assistant --help`, a group's help and a command's build the whole parser without torch, OpenCV, the
    simulator, the planners or the recognizers (a fresh interpreter, so nothing was imported before)."""
    code = ("import json, sys\nfrom assistant.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in %r)))" % (argv, HEAVY))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == []
    assert "usage: assistant" in done.stdout


def test_every_command_takes_json_and_quiet():
    """`--json` on every command; `--quiet` on every one but `enrol`, whose prompts are its work."""
    missing = []
    for words, parser in leaf_commands():
        wanted = {"--json"} if words == ("enrol",) else {"--json", "--quiet"}
        if not wanted <= flags(parser):
            missing.append(f"{' '.join(words)}: {sorted(wanted - flags(parser))}")
    assert not missing, missing


@pytest.mark.parametrize("argv, code, words", [
    (["eval", "placement", "--scenes", "0"], 2, "--scenes must be at least 1"),
    (["eval", "sampling", "--scenes", "1", "--sharpness", "-1"], 2, "must be positive"),
    (["eval", "distractors", "--scenes", "0"], 2, "--scenes must be at least 1"),
    (["bench", "perception", "--scenes", "0"], 2, "--scenes must be at least 1"),
    (["bench", "plan", "--repeats", "-1"], 2, "zero or more"),
    (["bench", "asr", "--scene-objects", "0"], 2, "--scene-objects must be"),
    (["run", "--text", "put the mug left of the bowl", "--seed", "-1"], 2, "zero or positive"),
    (["run", "--text", "put the mug left of the bowl", "--rate", "--quiet"], 2, "drop one of them"),
    (["run", "--text", "fly me to the moon"], 5, ""),
    (["scene", "show", "--scene-seed", "1", "--figure", "OUT/a.jpg"], 2, "must end in .png"),
    (["scene", "relations", "--scene", "OUT/none.json"], 2, "does not exist"),
    (["dataset", "generate", "--scenes", "1", "--width", "0", "--out", "OUT/d"], 2, "32..2048"),
    (["eval", "relnet", "--data", "OUT/nodata"], 3, ""),
    (["eval", "spatial", "--data", "OUT/nodata"], 3, ""),
    (["cache", "teacher", "--data", "OUT/nodata", "--out", "OUT/c"], 3, ""),
    (["hallucinate", "--data", "OUT/nodata", "--image", "1", "--reference", "a", "--subject", "b",
      "--relation", "left", "--figure", "OUT/h.png"], 3, ""),
    (["train", "relnet", "--data", "OUT/nodata", "--out", "OUT/r", "--size", "30x20"], 2, "multiples of 8"),
    (["export", "relnet", "--checkpoint", "OUT/none.pt", "--out-file", "OUT/x.pt"], 2, ""),
    (["export", "spatial", "--checkpoint", "OUT/none.pt", "--out-file", "OUT/x.pt"], 2, ""),
    (["listen", "--wav", "OUT/none.wav"], 2, ""),
    (["train", "asr", "--recordings", "OUT/none", "--out", "OUT/m"], 2, ""),
    (["study", "make", "--participants", "1", "--gripper-width", "nan", "--out-file", "OUT/s.json"], 2, "finite"),
    (["study", "replay", "OUT/none.json", "--out", "OUT/r"], 2, ""),
    (["study", "replay", "studies/paper.json", "--out", "OUT/r", "--retries", "9"], 2, "--retries 9"),
    (["study", "report", "OUT/none"], 2, "no trial log"),
    (["reproduce", "weights", "--until", "nothing", "--work", "OUT/w"], 2, ""),
    (["run", "--text", "x", "--no-such-flag"], 2, "unrecognized arguments"),
    (["eval", "placement", "--scenes", "many"], 2, "invalid int value"),
    (["scene", "show", "--figure", "OUT/a.png"], 2, "one of the arguments"),
])
def test_under_json_an_error_is_one_json_object(argv, code, words, tmp_path, cli):
    """Every command's error, argparse's own included: the exit code, the message on stderr, and on stdout one
    JSON object {"ok": false, "message", "exit_code"} and nothing else."""
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    done = cli(*argv, "--json")
    assert done.returncode == code, done.stderr
    lines = done.stdout.splitlines()
    error = json.loads(lines[-1])
    assert error["ok"] is False and error["exit_code"] == code and words in error["message"]
    assert error["message"] in done.stderr and "Traceback" not in done.stderr
    assert len(lines) == 1 or argv[0] == "run", lines  # a run that started prints its record with these fields


def test_without_json_an_error_is_only_a_message(cli):
    done = cli("eval", "placement", "--scenes", "0")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == "assistant: error: --scenes must be at least 1\n"


@pytest.mark.parametrize("old, new, argv", [
    ("--seed", "--scene-seed", ["scene", "relations", "--seed", "3"]),
    ("--out", "--figure", ["scene", "show", "--scene-seed", "3", "--out", "x.png"]),
    ("--sample-seed", "--seed", ["run", "--text", "x", "--sample-seed", "4"]),
    ("--first-seed", "--first-scene", ["eval", "placement", "--first-seed", "5"]),
    ("--frames", "--scenes", ["bench", "perception", "--frames", "6"]),
    ("--tasks", "--scenes", ["bench", "plan", "--tasks", "7"]),
    ("--trials", "--repeats", ["bench", "plan", "--trials", "8"]),
    ("--repeats", "--retries", ["study", "replay", "s.json", "--out", "r", "--repeats", "1"]),
    ("--checkpoint", "--relnet-weights", ["cache", "teacher", "--data", "d", "--out", "c", "--checkpoint", "r.pt"]),
    ("--max-images", "--limit", ["cache", "teacher", "--data", "d", "--out", "c", "--max-images", "9"]),
    ("--max-images", "--limit", ["train", "relnet", "--data", "d", "--out", "o", "--max-images", "9"]),
    ("--max-examples", "--limit", ["train", "spatial", "--data", "d", "--cache", "c", "--out", "o",
                                   "--max-examples", "9"]),
    ("--checkpoint", "--spatial-weights", ["bench", "spatial", "--checkpoint", "s.pt"]),
    ("--out", "--out-file", ["export", "spatial", "--checkpoint", "c.pt", "--out", "e.pt"]),
    ("--out", "--out-file", ["study", "make", "--out", "s.json"]),
])
def test_an_old_flag_name_still_parses_into_the_new_one(old, new, argv):
    """Hidden from --help, an old name stores what the new one would, and leaves a note naming the new one."""
    args = build_parser().parse_args(argv)
    value = argv[argv.index(old) + 1]
    new_value = getattr(args, new.lstrip("-").replace("-", "_"))
    assert str(new_value) == value or str(new_value) == str(Path(value))
    assert args._renamed_notes == [f"{old} is now {new}; the old name will go"]


def test_an_old_flag_name_says_so_unless_quiet(cli):
    loud = cli("eval", "placement", "--first-seed", "0", "--scenes", "0")
    assert "assistant: note: --first-seed is now --first-scene" in loud.stderr
    quiet = cli("eval", "placement", "--first-seed", "0", "--scenes", "0", "--quiet")
    assert quiet.stderr == "assistant: error: --scenes must be at least 1\n"  # the error still shows


def test_old_names_are_hidden_from_help():
    """No command shows an old name; each hidden name is an old one."""
    for words, parser in leaf_commands():
        assert not flags(parser) & {"--sample-seed", "--first-seed", "--frames", "--tasks", "--max-images"}, words
        hidden = {s for a in parser._actions if a.help == argparse.SUPPRESS for s in a.option_strings}
        assert hidden <= {"--seed", "--out", "--sample-seed", "--first-seed", "--frames", "--tasks", "--trials",
                          "--repeats", "--checkpoint", "--max-images", "--max-examples", "--condition"}, words


def _vocabulary_rows() -> list[tuple[list[str], list[tuple[str, ...]]]]:
    """(flags, commands, groups, described) of each row of docs/cli.md's vocabulary table: the commands named, the
    groups named as `train *`, and whether the cell describes its commands in prose ("every command that prints")."""
    table = CLI_DOC.read_text().split("## The vocabulary", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in table.splitlines()[4:]:
        if not line.startswith("| `--"):
            continue
        flag_cell, _, commands_cell = line.strip("|").split(" | ")
        names = re.findall(r"`(--[a-z-]+)", flag_cell)
        commands = [tuple(c.split()) for c in re.findall(r"`([a-z]+(?: [a-z]+)?)`", commands_cell)]
        groups = re.findall(r"`([a-z]+) \*`", commands_cell)  # `train *`: every command of the group
        described = bool(re.search(r"every|likewise|the network", commands_cell))  # a prose cell
        rows.append((names, commands, groups, described))
    return rows


def test_the_vocabulary_table_is_what_the_commands_take():
    """Each command docs/cli.md names for a flag has that flag."""
    leaves = dict(leaf_commands())
    rows = _vocabulary_rows()
    assert len(rows) >= 20
    wrong = []
    for names, commands, _, _ in rows:
        for command in commands:
            if command in leaves:
                wrong += [f"{' '.join(command)} {n}" for n in names if n not in flags(leaves[command])]
            else:
                wrong.append(f"no command {' '.join(command)}")
    assert not wrong, wrong


def test_the_vocabulary_table_names_every_command_that_takes_a_flag():
    """A row that lists its commands lists all of them: a command with the flag is in the row or its group."""
    leaves = dict(leaf_commands())
    missing = []
    for names, commands, groups, described in _vocabulary_rows():
        if described:
            continue
        for name in names:
            missing += [f"{' '.join(c)} {name}" for c, parser in leaves.items()
                        if name in flags(parser) and c not in commands and c[0] not in groups]
    assert not missing, missing
