"""The README's commands exist: each `assistant ...` line of its shell blocks parses with the real parser."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from assistant.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"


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
