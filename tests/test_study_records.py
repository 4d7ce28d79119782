"""Study trial records, the durable JSON-lines log, and the report's statistics on known answers."""

from __future__ import annotations

import math

import pytest

from assistant.study.log import TrialLog, read_log
from assistant.study.records import RecordError, TrialRecord, failure_stage_of
from assistant.study.report import mean_ci, summarize


def record(participant="P01", trial=0, relation="left", success=True, likert=9, stage=None) -> TrialRecord:
    return TrialRecord(participant=participant, trial=trial, text="place the duck left of the box", relation=relation,
                       subject="duck", reference="box", scene={}, speech_mode="text", robot="panda",
                       heatmaps="oracle", heatmap_model=None, success=success, likert=likert,
                       rater="simulated" if likert else "none", failure_stage=stage, seconds=1.0)


def test_records_round_trip_through_json():
    """A record read back from its JSON equals the original, whole."""
    original = record()
    assert TrialRecord.from_json(original.to_json()) == original


@pytest.mark.parametrize("likert", [0, 11, 7.5, True, "8"])
def test_bad_likert_values_are_rejected(likert):
    """Likert is an integer 1..10 (or null when nothing was placed); anything else is refused by name."""
    with pytest.raises(RecordError, match="likert"):
        record(likert=likert)


def test_failure_stage_must_match_success():
    """A failure names a known stage; a success names none."""
    with pytest.raises(RecordError, match="failure_stage"):
        record(success=False, stage=None)
    with pytest.raises(RecordError, match="failure_stage"):
        record(success=False, stage="gremlins")
    with pytest.raises(RecordError, match="no failure_stage"):
        record(success=True, stage="planning")


def test_failure_stage_of_maps_pipeline_stages():
    """The last failed stage decides; all ok but unsuccessful means the relation was wrong."""
    ok = {"stage": "ik", "status": "ok"}
    assert failure_stage_of([ok]) == "wrong_relation"
    assert failure_stage_of([ok, {"stage": "plan_approach", "status": "no_path"}]) == "planning"
    assert failure_stage_of([ok, {"stage": "check_home", "status": "no_path"}]) == "planning"
    assert failure_stage_of([{"stage": "reach", "status": "out_of_reach"}]) == "no_reachable_place"
    assert failure_stage_of([{"stage": "ik", "status": "out_of_reach"}, {"stage": "descend", "status": "execution_failed"}]) == "execution"


def test_log_appends_and_tolerates_a_torn_last_line(tmp_path):
    """A half-written last line is ignored on read and cut on reopen; earlier lines stay byte-identical."""
    path = tmp_path / "trials.jsonl"
    with TrialLog.open(path) as log:
        log.append(record(trial=0))
        log.append(record(trial=1))
    intact = path.read_bytes()
    with open(path, "ab") as f:
        f.write(b'{"format":"assistant-study-trial/1","participant":"P0')  # killed mid-write
    contents = read_log(path)
    assert [r.trial for r in contents.records] == [0, 1] and contents.torn
    with TrialLog.open(path) as log:
        assert log.repaired
        log.append(record(trial=2))
    assert path.read_bytes().startswith(intact)
    contents = read_log(path)
    assert [r.trial for r in contents.records] == [0, 1, 2] and not contents.torn


def test_corruption_in_the_middle_is_an_error(tmp_path):
    """Only the last line can be torn by an interrupted append; a bad middle line is reported with its number."""
    path = tmp_path / "trials.jsonl"
    line = (__import__("json").dumps(record().to_json()) + "\n").encode()
    path.write_bytes(line + b"garbage\n" + line)
    with pytest.raises(RecordError, match=":2"):
        read_log(path)


def test_mean_ci_matches_a_hand_computed_t_interval():
    """Values 8, 9, 10: mean 9, s = 1, t(0.975, 2) = 4.3027, half-width 4.3027 / sqrt(3) = 2.4841."""
    ci = mean_ci([8, 9, 10])
    assert ci.mean == pytest.approx(9.0)
    assert ci.high - ci.mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert ci.low == pytest.approx(9.0 - 2.484138, rel=1e-5)
    assert mean_ci([7]).low is None


def test_report_on_a_hand_made_log():
    """Known answers: rates per relation and overall, missing Likert counted as 1, failures by stage."""
    records = [
        record(trial=0, relation="left", likert=10),
        record(trial=1, relation="left", likert=8),
        record(trial=2, relation="left", success=False, likert=3, stage="wrong_relation"),
        record(trial=3, relation="right", likert=9),
        record(trial=4, relation="behind", success=False, likert=None, stage="no_reachable_place"),
        record(participant="P02", trial=0, relation="behind", likert=9),
    ]
    report = summarize(records)
    rows = {row.relation.value: row for row in report.rows}
    assert rows["left"].success == pytest.approx(2 / 3)
    assert rows["left"].likert.mean == pytest.approx(7.0)
    assert rows["right"].success == 1.0 and rows["right"].likert.low is None
    assert rows["behind"].likert.mean == pytest.approx(5.0)  # (1 + 9) / 2
    assert rows["inside"].trials == 0
    assert report.success == pytest.approx(4 / 6)
    assert report.likert.mean == pytest.approx((10 + 8 + 3 + 9 + 1 + 9) / 6)
    assert report.failures["wrong_relation"] == 1 and report.failures["no_reachable_place"] == 1
    assert report.failures["speech"] == 0 and report.participants == 2
    assert "| to the left of | 3 | 0.67 | 0.87 |" in report.to_markdown()
