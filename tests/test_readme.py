"""The README's commands exist: each `assistant ...` line of its shell blocks parses with the real parser."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from assistant.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
CI = Path(__file__).resolve().parents[1] / ".ci" / "run"


def readme_commands() -> list[str]:
    """Every `assistant ...` command in the README's bash blocks (after `&&` too), comments removed."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    commands = []
    for line in "\n".join(blocks).splitlines():
        line = line.split(" #", 1)[0].strip()
        for part in line.split("&&"):
            part = part.strip()
            if part.startswith("assistant "):
                commands.append(part)
    return commands


def test_the_readme_has_its_quick_starts():
    """The front door shows a typed run, a spoken run and a study replay."""
    commands = readme_commands()
    assert any(c.startswith("assistant run --text") for c in commands)
    assert any(c.startswith("assistant run --wav") for c in commands)
    assert any(c.startswith("assistant study replay") for c in commands)


@pytest.mark.parametrize("command", readme_commands())
def test_every_readme_command_parses(command: str):
    """Each command and its flags are ones the console script accepts (parsing only, nothing runs)."""
    args = build_parser().parse_args(shlex.split(command)[1:])
    assert callable(args.handler)


def _apt_packages(text: str) -> set[str]:
    line = next(line for line in text.splitlines() if "apt-get install" in line)
    words = re.split(r"[;}|&>]", line.split("apt-get install", 1)[1])[0].split()
    return {w for w in words if not w.startswith("-")}


def test_the_readmes_test_command_is_what_ci_runs():
    """The README's second set-up command and `.ci/run` install the same Debian tools (as root), the same way,
    then run the fast lane and the slow lane."""
    setup = next(c for c in "\n".join(re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)).splitlines()
                 if "pip install -e '.[test,ray]'" in c)
    ci = CI.read_text()
    assert _apt_packages(setup) == _apt_packages(ci) == {"espeak-ng", "sox", "sphinxtrain", "sphinxbase-utils",
                                                           "pocketsphinx"}
    assert '"$(id -u)" != 0' in setup and '"$(id -u)" = 0' in ci  # only as root
    install = "python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e '.[test,ray]'"
    assert install in setup and install in ci
    assert setup.endswith('python -m pytest -q -m "not slow" && python -m pytest -q -m slow')
    assert 'python -m pytest -q "$@"' in ci and '-m "not slow"; fast=$?' in ci and "-m slow; slow=$?" in ci
