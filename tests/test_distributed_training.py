"""`train relnet` and `train spatial` under torchrun: two CPU processes (gloo) take a few steps, and a run resumes
with another number of processes than the one that saved it, in both directions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.models.checkpoint import safe_load, save_checkpoint
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.training.teacher_cache import CacheRequest, build_teacher_cache

pytestmark = pytest.mark.slow

RELNET_KEYS = {"format", "config", "model", "step", "train", "optimizer", "scheduler", "rng", "metrics"}
SPATIAL_KEYS = RELNET_KEYS - {"scheduler"}


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> tuple[Path, Path]:
    """A 3-scene dataset and a teacher cache of it made by a narrow random RelNet of the default input size (the
    grid `train spatial`'s default network needs)."""
    root = tmp_path_factory.mktemp("ddp")
    data = root / "data"
    generate_dataset(GenerationRequest(out=data, split="train", scenes=3, views=2, seed=11, workers=1, width=96,
                                       height=72), progress=False)
    torch.manual_seed(0)
    relnet = RelNet(RelNetConfig(base_width=8)).eval()
    checkpoint = root / "relnet.pt"
    save_checkpoint(checkpoint, {"config": relnet.config.to_json(), "model": relnet.state_dict(), "step": 1})
    build_teacher_cache(CacheRequest(data=data, checkpoint=checkpoint, out=root / "cache", pairs_per_image=2,
                                     threads=1), progress=False)
    return data, root / "cache"


def torchrun(*argv: str) -> subprocess.CompletedProcess:
    """`torchrun --standalone --nproc-per-node 2 -m assistant ARGV` (gloo: the CPU)."""
    return subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                           "-m", "assistant", *map(str, argv)], capture_output=True, text=True, timeout=1200)


def _log(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]


def _check_resumes_across_process_counts(cli, tmp_path: Path, command: list[str], keys: set[str]) -> None:
    common = [*command, "--steps", "4", "--batch", "4", "--checkpoint-every", "2", "--threads", "1", "--device",
              "cpu", "--json", "--quiet"]
    two_then_one = tmp_path / "two_then_one"
    done = torchrun(*common, "--out", two_then_one, "--stop-at", "2")
    assert done.returncode == 0, done.stderr[-3000:]
    reports = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert len(reports) == 1 and reports[0]["step"] == 2  # the first process alone reports
    saved = safe_load(two_then_one / "last.pt")
    assert set(saved) == keys and saved["step"] == 2
    assert not any(name.startswith("module.") for name in saved["model"])  # the network's own keys, not DDP's
    assert [(e["step"], e["processes"]) for e in _log(two_then_one)] == [(2, 2)]  # logged at the stop
    resumed = cli(*common, "--out", two_then_one, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout)["step"] == 4 and safe_load(two_then_one / "last.pt")["step"] == 4
    assert [(e["step"], e.get("processes", 1)) for e in _log(two_then_one)] == [(2, 2), (4, 1)]

    one_then_two = tmp_path / "one_then_two"
    assert cli(*common, "--out", one_then_two, "--stop-at", "2").returncode == 0
    done = torchrun(*common, "--out", one_then_two, "--resume")
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.splitlines()[-1])["step"] == 4
    log = _log(one_then_two)
    assert [(e["step"], e.get("processes", 1)) for e in log] == [(2, 1), (4, 2)]
    assert all(e["loss"] == e["loss"] for e in log)  # finite: no NaN from a mismatched resume
    assert safe_load(one_then_two / "last.pt")["step"] == 4


def test_relnet_trains_on_two_processes_and_resumes_with_one_and_the_reverse(cli, tmp_path, tiny_data):
    data, _ = tiny_data
    _check_resumes_across_process_counts(cli, tmp_path, ["train", "relnet", "--data", data, "--size", "64x48",
                                                         "--base-width", "8"], RELNET_KEYS)


def test_spatial_trains_on_two_processes_and_resumes_with_one_and_the_reverse(cli, tmp_path, tiny_data):
    data, cache = tiny_data
    _check_resumes_across_process_counts(cli, tmp_path, ["train", "spatial", "--data", data, "--cache", cache],
                                         SPATIAL_KEYS)


def test_a_batch_that_does_not_split_over_the_processes_is_refused(tmp_path, tiny_data):
    data, _ = tiny_data
    done = torchrun("train", "relnet", "--data", data, "--out", tmp_path / "odd", "--size", "64x48", "--base-width",
                    "8", "--steps", "1", "--batch", "5", "--threads", "1", "--device", "cpu", "--quiet")
    assert done.returncode != 0
    assert "--batch 5 does not split over 2 processes; give a multiple of 2" in done.stderr
    assert not (tmp_path / "odd" / "last.pt").exists()
