"""Study files from `study make`, and resumable replays through the real pipeline (--speech text)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest

from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG
from assistant.study.log import read_log
from assistant.study.make import MakeSettings, make_study
from assistant.study.replay import ReplaySettings, replay_study
from assistant.study.study_file import parse_study

VOCABULARY = load_vocabulary()


def test_make_is_deterministic_balanced_and_feasible():
    """Same seed, same file; relations balanced to within one; each trial parses back and can be done."""
    settings = MakeSettings(participants=3, trials=8, seed=5)
    study = make_study(settings, VOCABULARY)
    assert study.to_text() == make_study(settings, VOCABULARY).to_text()
    assert make_study(MakeSettings(3, 8, 6), VOCABULARY).to_text() != study.to_text()
    assert parse_study(study.to_json()).to_text() == study.to_text()
    counts = Counter(t.relation for _, t in study.trials())
    assert set(counts) == set(Relation) and max(counts.values()) - min(counts.values()) <= 1
    parser = Parser(VOCABULARY)
    for participant, trial in study.trials():
        per_participant = Counter(t.relation for t in participant.trials)
        assert max(per_participant.values()) - min(per_participant.values()) <= 1
        parsed = parser.parse(trial.text)
        assert (parsed.subject, parsed.reference, parsed.relation) == (trial.subject, trial.reference, trial.relation)
        assert trial.subject != trial.reference and trial.scene.held == trial.subject
        assert CATALOG[trial.subject].graspable and trial.subject != "teddy bear"
        assert trial.scene.objects[0].name == trial.reference
        assert trial.subject not in [o.name for o in trial.scene.objects]
        if trial.relation is Relation.INSIDE:
            assert CATALOG[trial.reference].container
        if trial.relation is Relation.ON_TOP:
            assert CATALOG[trial.reference].support


@pytest.mark.slow
def test_replay_resumes_without_redoing_trials(tmp_path):
    """A second replay on the same folder runs nothing and leaves the log byte-identical."""
    study = make_study(MakeSettings(1, 2, 3), VOCABULARY)
    settings = ReplaySettings(speech="text", heatmaps="oracle")
    first = replay_study(study, tmp_path, settings, VOCABULARY, progress=False)
    assert (first.ran, first.total) == (2, 2)
    log = (tmp_path / "trials.jsonl").read_bytes()
    again = replay_study(study, tmp_path, settings, VOCABULARY, progress=False)
    assert (again.done_before, again.ran) == (2, 0)
    assert (tmp_path / "trials.jsonl").read_bytes() == log
    records = read_log(tmp_path / "trials.jsonl").records
    assert [r.key for r in records] == [("P01", 0), ("P01", 1)]
    for r in records:
        assert r.heatmaps == "oracle" and r.robot == "panda" and (r.success or r.failure_stage)
    with pytest.raises(Exception, match="other settings"):
        replay_study(study, tmp_path, ReplaySettings(speech="text", heatmaps="oracle", robot="ur5"), VOCABULARY,
                     progress=False)


def test_a_replay_that_stopped_before_any_trial_does_not_claim_the_folder(tmp_path):
    """A --speech audio replay that cannot start (no recognizer here) logs nothing and leaves no manifest, and
    a folder whose manifest has no logged trial behind it is taken over: a text replay then runs in it."""
    from assistant.errors import AssistantError

    study = make_study(MakeSettings(1, 1, 2), VOCABULARY)  # any one trial does: seed 2's puts a bottle into a tray
    with pytest.raises(AssistantError):
        replay_study(study, tmp_path, ReplaySettings(speech="audio", heatmaps="oracle"), VOCABULARY, progress=False)
    assert not (tmp_path / "replay.json").exists()
    (tmp_path / "replay.json").write_text('{"format": "assistant-replay/1", "speech": "audio"}\n')  # an older start
    result = replay_study(study, tmp_path, ReplaySettings(speech="text", heatmaps="oracle"), VOCABULARY, progress=False)
    assert (result.ran, result.total) == (1, 1)
    assert '"speech": "text"' in (tmp_path / "replay.json").read_text()


@pytest.mark.slow
def test_sigkill_mid_replay_then_rerun_gives_every_trial_once(tmp_path):
    """SIGKILL after the first logged trial; the rerun completes the set, earlier records byte-identical."""
    study_file = tmp_path / "study.json"
    study_file.write_text(make_study(MakeSettings(2, 2, 11), VOCABULARY).to_text())
    out = tmp_path / "replay"
    command = [sys.executable, "-m", "assistant", "study", "replay", str(study_file), "--out", str(out),
               "--speech", "text", "--heatmaps", "oracle"]
    log = out / "trials.jsonl"
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log.exists() and log.read_bytes().count(b"\n") >= 1):
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    before = log.read_bytes()
    complete = before[: before.rfind(b"\n") + 1]
    assert 1 <= complete.count(b"\n") < 4
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = log.read_bytes()
    assert after.startswith(complete)
    keys = [r.key for r in read_log(log).records]
    assert sorted(keys) == [("P01", 0), ("P01", 1), ("P02", 0), ("P02", 1)] and len(set(keys)) == 4


def test_replay_settings_name_the_acoustic_model_only_when_one_is_used():
    """Replays made before --acoustic-model existed keep the same settings record, so they resume."""
    assert ReplaySettings("audio").to_json() == {"speech": "audio", "robot": "panda", "heatmaps": "auto", "repeats": 2}
    assert ReplaySettings("audio", acoustic_model="/m").to_json()["acoustic_model"] == "/m"


@pytest.mark.slow
def test_a_reference_the_camera_cannot_see_is_a_perception_failure_and_the_replay_goes_on(tmp_path):
    """The camera turned away from the reference: the trial fails at "perception" with the message
    naming it (the arm does not move), and the replay records it instead of stopping on it."""
    from dataclasses import replace

    from assistant.study.report import summarize

    study = make_study(MakeSettings(1, 1, 3), VOCABULARY)
    participant = study.participants[0]
    trial = participant.trials[0]
    reference = next(o for o in trial.scene.objects if o.name == trial.reference)
    side = -1.0 if reference.position[1] > 0 else 1.0  # look down at the table's other side, 40 cm from it
    away = replace(trial.scene.viewpoint, target=(reference.position[0], reference.position[1] + side * 0.40,
                                                   trial.scene.viewpoint.target[2]), distance=0.3, elevation=90.0)
    hidden = replace(trial, scene=replace(trial.scene, viewpoint=away))
    study = replace(study, participants=(replace(participant, trials=(hidden,)),))
    result = replay_study(study, tmp_path, ReplaySettings(speech="text", heatmaps="oracle"), VOCABULARY, progress=False)
    assert (result.ran, result.total) == (1, 1)
    (record,) = read_log(tmp_path / "trials.jsonl").records
    assert not record.success and record.failure_stage == "perception"
    assert f"I cannot see the {trial.reference} from here" in record.message
    assert summarize([record]).failures["perception"] == 1
