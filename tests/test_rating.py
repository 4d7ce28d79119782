"""The person at the keyboard rates a placement; the record says whose verdict it holds."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from assistant.cli import main
from assistant.scene.rating import Rating, ask_human_rating

SIMULATED = Rating(success=True, likert=9, score=0.9, upright=True, on_table=True)


@pytest.mark.parametrize("answers, likert, success, rater", [
    ("", 9, True, "simulated"),  # no terminal: </dev/null
    ("great\nmaybe\n0\n", 9, True, "simulated"),  # nothing but invalid answers, then end of input
    ("4\n", 4, True, "human+simulated"),  # the Likert score only
    ("11\n4\nn\n", 4, False, "human"),
])
def test_the_rater_is_human_only_for_what_a_human_answered(answers, likert, success, rater):
    """End of input keeps the simulated verdict for what was not answered, and the rater field says so."""
    rating = ask_human_rating(io.StringIO(answers), io.StringIO(), suggested=SIMULATED)
    assert (rating.likert, rating.success, rating.rater) == (likert, success, rater)


@pytest.mark.slow
def test_run_rate_without_answers_keeps_the_simulated_rater_in_every_record(tmp_path: Path, monkeypatch, capsys):
    """`run --rate </dev/null --out DIR --json`: printed record and trial.json both say "simulated", with a note;
    a person's answers reach trial.json too."""
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    code = main(["run", "--text", "put the duck into the bowl", "--heatmaps", "oracle", "--rate", "--json",
                 "--out", str(tmp_path / "a")])
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    assert code == 0 and printed["rating"]["rater"] == "simulated"
    assert "no rating was given" in captured.err
    assert json.loads((tmp_path / "a" / "trial.json").read_text()) == printed
    monkeypatch.setattr("sys.stdin", io.StringIO("3\nn\n"))
    assert main(["run", "--text", "put the duck into the bowl", "--heatmaps", "oracle", "--rate", "--json",
                 "--out", str(tmp_path / "b")]) == 7
    stored = json.loads((tmp_path / "b" / "trial.json").read_text())
    assert (stored["rating"]["rater"], stored["likert"], stored["success"]) == ("human", 3, False)
