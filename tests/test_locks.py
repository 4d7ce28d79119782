"""One writer per output folder: a second replay or dataset generation is refused naming the first; the report
refuses a log that holds a trial twice."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from assistant.cli import main
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.locks import FolderBusyError, folder_lock
from assistant.study.records import RecordError, TrialRecord
from assistant.study.report import summarize

HOLD = ("import sys; from pathlib import Path; from assistant.locks import folder_lock\n"
        "with folder_lock(Path(sys.argv[1]), 'study replay'):\n"
        "    print('held', flush=True); sys.stdin.read()\n")


@pytest.fixture
def held(tmp_path):
    """`held(folder)`: another process holds `folder`'s lock until the test ends (or kills it)."""
    holders: list[subprocess.Popen] = []

    def hold(folder: Path) -> subprocess.Popen:
        holder = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)
        holders.append(holder)
        assert holder.stdout.readline().strip() == "held"
        return holder

    yield hold
    for holder in holders:
        holder.kill()
        holder.wait()


def test_a_second_replay_into_a_busy_folder_is_refused_naming_the_first(tmp_path, held, capsys):
    """While another replay holds the folder, `study replay` and `dataset generate` exit 2 naming its pid."""
    out = tmp_path / "replay"
    holder = held(out)
    assert main(["study", "replay", "studies/paper.json", "--out", str(out), "--heatmaps", "oracle"]) == 2
    error = capsys.readouterr().err
    assert f"{out} is in use by another study replay (pid {holder.pid}" in error and "Traceback" not in error
    assert not (out / "trials.jsonl").exists()
    assert main(["dataset", "generate", "--scenes", "1", "--out", str(out), "--workers", "1"]) == 2
    assert f"pid {holder.pid}" in capsys.readouterr().err


def test_a_killed_holder_leaves_no_stale_lock(tmp_path, held):
    """The kernel drops the lock with its process: after SIGKILL the folder can be taken at once."""
    out = tmp_path / "replay"
    holder = held(out)
    with pytest.raises(FolderBusyError):
        with folder_lock(out, "test"):
            pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with folder_lock(out, "test"):
        assert (out / ".lock").exists()


def test_the_lock_file_does_not_make_a_new_dataset_folder_look_foreign(tmp_path):
    """A folder holding only the lock file is still an empty folder to the dataset generator."""
    out = tmp_path / "data"
    with folder_lock(out, "test"):
        pass
    report = generate_dataset(GenerationRequest(out=out, split="train", scenes=1, views=1, seed=0, width=64, height=48,
                                                workers=1), progress=False)
    assert report.scenes_total == 1 and report.images == 1


def _record(participant: str, trial: int) -> TrialRecord:
    return TrialRecord(participant=participant, trial=trial, text="place the duck left of the box", relation="left",
                       subject="duck", reference="box", scene={}, speech_mode="text", robot="panda",
                       heatmaps="oracle", heatmap_model=None, success=True, likert=9, rater="simulated",
                       failure_stage=None, seconds=1.0)


def test_the_report_refuses_a_trial_logged_twice():
    """Two records of (P01, 3) would count 3 trials for 2 and narrow the interval: refused, naming the key."""
    assert summarize([_record("P01", 3), _record("P02", 3)]).trials == 2
    with pytest.raises(RecordError, match=r"1 trial\(s\) more than once \(P01 trial 3\)"):
        summarize([_record("P01", 3), _record("P02", 3), _record("P01", 3)])
