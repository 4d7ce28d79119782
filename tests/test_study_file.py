"""Study files: every field of a trial, a voice and the file itself is checked, and named when wrong."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from assistant.errors import SceneFileError
from assistant.study.study_file import StudyFileError, load_study, parse_study

PAPER = json.loads(Path("studies/paper.json").read_text())


def _with(change) -> dict:
    data = copy.deepcopy(PAPER)
    data["participants"] = data["participants"][:1]
    change(data, data["participants"][0], data["participants"][0]["trials"][0])
    return data


@pytest.mark.parametrize("change, words", [
    (lambda d, p, t: t.update(index="x"), "trials[0].index must be a whole number, got 'x'"),
    (lambda d, p, t: t.update(index=2.5), "trials[0].index must be a whole number"),
    (lambda d, p, t: t.update(seed=-1), "trials[0].seed is -1; give a whole number in 0..4294967295"),
    (lambda d, p, t: t.update(seed=True), "trials[0].seed must be a whole number"),
    (lambda d, p, t: t.update(seed=float("inf")), "trials[0].seed must be a whole number"),
    (lambda d, p, t: t.update(text=""), "trials[0].text must be a non-empty string"),
    (lambda d, p, t: t.update(subject=["duck"]), "trials[0].subject must be a non-empty string"),
    (lambda d, p, t: p.update(voice={"name": "en-us", "speed": 1e9, "pitch": 50}), "voice.speed is 1000000000.0"),
    (lambda d, p, t: p.update(voice={"name": "en-us", "speed": 150, "pitch": "high"}), "voice.pitch must be a whole"),
    (lambda d, p, t: p.update(trials="all"), "participants[0].trials must be a list"),
    (lambda d, p, t: d.update(participants={"P01": {}}), "field 'participants' must be a list"),
    (lambda d, p, t: d.update(made_by="me"), "field 'made_by' must be an object"),
])
def test_a_bad_field_is_named(change, words):
    """Strings, fractions, negatives and out-of-range voices are refused naming the field, not a ValueError."""
    with pytest.raises(StudyFileError) as info:
        parse_study(_with(change), where="s.json")
    assert words in str(info.value)


def test_a_trial_scene_in_the_robots_place_is_refused_by_the_study():
    """A study scene with an object where the robot stands is refused when the study is read, naming the trial."""
    def move(d, p, t):
        t["scene"]["objects"][0]["position"] = [0.84, 0.0]
    with pytest.raises(SceneFileError, match=r"participants\[0\]\.trials\[0\]\.scene: objects\[0\]\.position"):
        parse_study(_with(move), where="s.json")


@pytest.mark.parametrize("content, words", [("[" * 100_000, "nested too deeply"), (b"\xff\xfe\x00", "not a text file"),
                                            (None, "cannot read study file")])
def test_a_file_that_is_no_study_is_one_message(content, words, tmp_path):
    """Deep nesting, binary bytes, a folder: each is a StudyFileError, never a traceback."""
    path = tmp_path / "s.json"
    if content is None:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(StudyFileError, match=words):
        load_study(path)
