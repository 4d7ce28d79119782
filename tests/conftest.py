"""Fixtures shared by the test modules."""

from __future__ import annotations

import io
import json
import shutil
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.pipeline.evaluate import placement_task
from assistant.pipeline.run import robot_holding
from assistant.scene.world import World


@pytest.fixture(autouse=True)
def torch_threads_kept() -> Iterator[None]:
    """Each test ends with torch's thread count as it began: an in-process command (`--threads`, default 2) sets it
    for the process, as a process of its own would, and every later test's tensors ran on those threads (where
    they outnumber the free cores, OpenMP's spinning threads wait on each other at every operation).

    Only once torch is loaded (the lane's test modules load it on collection); a test that loads it itself keeps
    what it sets.
    """
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    yield
    if torch is not None and torch.get_num_threads() != before:
        torch.set_num_threads(before)


@pytest.fixture
def ur5_holding() -> Iterator[Callable[[int], tuple[World, Robot, str]]]:
    """`ur5_holding(seed)`: placement task `seed`'s world with the UR5 at home holding its subject.

    Returns (world, robot, subject); every world made is closed after the test.
    """
    worlds: list[World] = []

    def make(seed: int) -> tuple[World, Robot, str]:
        instruction, spec = placement_task(seed)
        world = spec.build()
        worlds.append(world)
        return world, robot_holding(world, get_profile("ur5"), instruction.subject), instruction.subject

    yield make
    for world in worlds:
        world.close()


@dataclass(frozen=True)
class CliResult:
    """What one `assistant ...` call left: its exit code and what it printed (like `subprocess.CompletedProcess`)."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(capsys, monkeypatch) -> Callable[..., CliResult]:
    """`cli("scene", "objects", "--json", stdin=None)`: the console script run in this process.

    The same `main` the `assistant` script calls, without a new interpreter's seconds of imports; `--help`
    (argparse's exit) comes back as its exit code. `stdin` feeds the command's standard input.
    """
    from assistant.cli import main

    def run(*argv: str, stdin: str | None = None) -> CliResult:
        capsys.readouterr()  # what the test printed before is not the command's
        if stdin is not None:
            monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exit_:
            code = int(exit_.code or 0)
        out, err = capsys.readouterr()
        return CliResult(code, out, err)

    return run


REGRESSION = Path(__file__).resolve().parents[1] / "recordings" / "voices_regression"
"""The committed regression recordings: 16 files per synthesizer family with their manifest."""


@pytest.fixture
def regression_sample(tmp_path) -> Path:
    """A folder of the regression set in small: per synthesizer family its first two instructions and its first
    negative, with their manifest (enough for `bench asr --hold-out` to calibrate on two families)."""
    rows = [json.loads(line) for line in (REGRESSION / "manifest.jsonl").read_text().splitlines()]
    keep = [r for f in ("espeak", "festival-ked", "festival-slt")
            for r in ([x for x in rows if x["family"] == f and x["relation"]][:2]
                      + [x for x in rows if x["family"] == f and not x["relation"]][:1])]
    for r in keep:
        shutil.copy(REGRESSION / r["file"], tmp_path / r["file"])
    (tmp_path / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in keep))
    return tmp_path


@pytest.fixture(scope="session")
def tiny_relnet(tmp_path_factory) -> Path:
    """A RelNet checkpoint (8 base channels, untrained, step 7) that loads as a trained one does: for the commands
    that read a RelNet file and the refusals that need one, without a training run."""
    import torch

    from assistant.models.checkpoint import save_checkpoint
    from assistant.models.relnet import RelNet, RelNetConfig

    torch.manual_seed(0)
    model = RelNet(RelNetConfig(base_width=8))
    path = tmp_path_factory.mktemp("relnet") / "relnet.pt"
    save_checkpoint(path, {"config": model.config.to_json(), "model": model.state_dict(), "step": 7})
    return path
