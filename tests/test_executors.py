"""`--executor local|ray`: the option on every command with independent items, and its refusals.

Fast lane: parsing, the local executor's contract (every item once, completion order, state built
once per process), the refusals (no Ray, a dead address: exit 6, nothing written) and the
reproducible files items write. The Ray runs themselves are in tests/test_ray_executor.py (slow).
"""

from __future__ import annotations

import os
import shlex
import socket
import sys
import time

import numpy as np
import pytest

from assistant.cli import build_parser
from assistant.cli.executor_options import EXECUTOR_COMMANDS, executor_argv
from assistant.executors import (ExecutorSettings, ExecutorUnavailableError, LocalExecutor, check_ray_address,
                                 in_order)
from assistant.errors import UsageError
from assistant.outputs import write_npz_atomic
from assistant.training.recipe import QUICK_SCALE, shipped_weights_recipe

REQUIRED = {  # the least each command needs besides the executor options
    "dataset generate": "--scenes 1 --out d",
    "cache teacher": "--data d --out c",
    "eval placement": "",
    "eval chains": "",
    "study replay": "studies/paper.json --out r",
    "reproduce weights": "",
}


@pytest.mark.parametrize("command", EXECUTOR_COMMANDS)
def test_every_command_with_items_takes_the_executor_options(command: str):
    """Default local, no address; `--executor ray --ray-address A` parses on each of the six commands."""
    base = [*command.split(), *shlex.split(REQUIRED[command])]
    args = build_parser().parse_args(base)
    assert (args.executor, args.ray_address) == ("local", None)
    args = build_parser().parse_args([*base, "--executor", "ray", "--ray-address", "10.0.0.5:6379"])
    assert (args.executor, args.ray_address) == ("ray", "10.0.0.5:6379")
    assert executor_argv(args) == ["--executor", "ray", "--ray-address", "10.0.0.5:6379"]


def test_an_unknown_executor_and_an_address_without_ray_are_usage_errors(cli, tmp_path):
    """argparse names the choices; an address for the local executor says to add --executor ray (exit 2)."""
    result = cli("dataset", "generate", "--scenes", "1", "--out", str(tmp_path / "d"), "--executor", "dask")
    assert result.returncode == 2 and "local" in result.stderr and "ray" in result.stderr
    result = cli("dataset", "generate", "--scenes", "1", "--out", str(tmp_path / "d"), "--ray-address", "auto")
    assert result.returncode == 2 and "--executor ray" in result.stderr
    assert not (tmp_path / "d").exists()
    with pytest.raises(UsageError):
        ExecutorSettings("local", workers=0)


@pytest.fixture
def without_ray(monkeypatch):
    """This interpreter as an install without the extra: `import ray` fails as it would there."""
    monkeypatch.setitem(sys.modules, "ray", None)


@pytest.mark.parametrize("argv", [
    "dataset generate --scenes 2 --views 1 --width 64 --height 48 --out {out}",
    "study replay studies/paper.json --out {out}",
    "cache teacher --data {out}_data --out {out}",
])
def test_missing_ray_is_exit_6_naming_the_extra_with_nothing_written(cli, tmp_path, without_ray, argv):
    """No Ray installed: exit 6, the message names `pip install -e '.[ray]'` and --executor local, no folder."""
    out = tmp_path / "out"
    if "cache" in argv:  # a dataset to read, so the refusal is the executor's, not the data's
        from assistant.dataset.generate import GenerationRequest, generate_dataset

        generate_dataset(GenerationRequest(out=tmp_path / "out_data", split="train", scenes=1, views=1, seed=1,
                                           width=64, height=48), progress=False)
    result = cli(*shlex.split(argv.format(out=out)), "--executor", "ray")
    assert result.returncode == 6, result.stderr
    assert "pip install -e '.[ray]'" in result.stderr and "--executor local" in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists()


def _dead_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_ray_address_is_exit_6_in_seconds_with_nothing_written(cli, tmp_path):
    """A dead HOST:PORT is refused before Ray is asked (Ray would retry it for a minute), nothing written."""
    pytest.importorskip("ray")
    out = tmp_path / "out"
    started = time.monotonic()
    result = cli("dataset", "generate", "--scenes", "2", "--out", str(out), "--executor", "ray",
                 "--ray-address", f"127.0.0.1:{_dead_port()}", "--json")
    assert result.returncode == 6
    assert "no Ray cluster answers" in result.stderr and "ray start --head" in result.stderr
    assert time.monotonic() - started < 10
    assert not out.exists()


def test_a_malformed_ray_address_names_the_forms(without_ray):
    """An address without a port says which forms work; a Ray Client address is checked the same way."""
    with pytest.raises(ExecutorUnavailableError, match="HOST:PORT"):
        check_ray_address("my-head-node")
    with pytest.raises(ExecutorUnavailableError, match="no Ray cluster answers"):
        check_ray_address(f"ray://127.0.0.1:{_dead_port()}", timeout=2)
    check_ray_address("auto")  # left to Ray, which finds `ray start`'s cluster itself


def _square(state, item):
    return state + item * item


def _pid_and_square(state, item):
    return os.getpid(), state, item * item


def test_the_local_executor_runs_every_item_once_with_its_state():
    """In this process (state built once) and in a pool (once per process): every position once, same values."""
    items = list(range(7))
    serial = dict(LocalExecutor(1).map(_square, items, setup=lambda: 100))
    assert serial == {i: 100 + i * i for i in items}
    pooled = list(LocalExecutor(2).map(_pid_and_square, items, setup=_hundred))
    assert sorted(p for p, _ in pooled) == items
    assert {p: r[1:] for p, r in pooled} == {i: (100, i * i) for i in items}
    assert os.getpid() not in {r[0] for _, r in pooled}


def _hundred() -> int:
    return 100


def test_in_order_holds_early_results_until_their_turn():
    """Completion order in, position order out."""
    assert [p for p, _ in in_order([(2, "c"), (0, "a"), (3, "d"), (1, "b")])] == [0, 1, 2, 3]


def test_npz_files_are_the_same_bytes_for_the_same_arrays(tmp_path, monkeypatch):
    """No time stamp in the file: every member carries zip's earliest date, and written again with the clock a day
    on, the same bytes; np.load reads it as savez's."""
    import zipfile

    arrays = dict(fields=np.arange(24, dtype=np.float16).reshape(1, 6, 2, 2), references=np.array(["bowl"]))
    write_npz_atomic(tmp_path / "a.npz", **arrays)
    now = time.time()
    with monkeypatch.context() as later:
        later.setattr(time, "time", lambda: now + 86400.0)  # what zipfile would stamp a member with
        write_npz_atomic(tmp_path / "b.npz", **arrays)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "a.npz") as archive:
        assert [m.date_time for m in archive.infolist()] == [(1980, 1, 1, 0, 0, 0)] * 2
    with np.load(tmp_path / "a.npz") as data:
        assert np.array_equal(data["fields"], arrays["fields"]) and data["references"].tolist() == ["bowl"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temporary left
    write_npz_atomic(tmp_path / "c.npz", compressed=True, **arrays)
    with np.load(tmp_path / "c.npz") as data:
        assert np.array_equal(data["fields"], arrays["fields"])


def test_a_recipe_stage_done_locally_stays_done_on_ray(tmp_path):
    """The executor options reach the dataset and cache stages, and are not part of a stage's settings."""
    local = shipped_weights_recipe(tmp_path, QUICK_SCALE)
    ray = shipped_weights_recipe(tmp_path, QUICK_SCALE, executor=("--executor", "ray", "--ray-address", "auto"))
    assert [s.settings() for s in local] == [s.settings() for s in ray]
    with_executor = [s.name for s in ray if "--executor" in s.args]
    assert with_executor == [s.name for s in ray if s.args[0] in ("dataset", "cache")]
    assert len(with_executor) == 8
