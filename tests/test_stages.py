"""One stage vocabulary from the arm to the trial record: `Stage`, `StageOutcome` and the timing log."""

from __future__ import annotations

import time

import pytest

from assistant.motion.place import PlaceOutcome
from assistant.motion.planning import MotionStatus
from assistant.stages import PICK_STAGES, PLANNING_STAGES, REACH_STAGES, Stage, StageLog, StageOutcome
from assistant.study.records import failure_stage_of


def test_a_timed_block_records_its_stage_status_and_time():
    """A block left alone is ok; a reported MotionStatus is stored as its serialized value; the time is the block's."""
    log = StageLog()
    with log.timed(Stage.IK):
        time.sleep(0.02)
    with log.timed(Stage.PLAN_APPROACH) as stage:
        stage.report(MotionStatus.NO_PATH, "no path in 2.0 s")
    first, second = log.outcomes
    assert first == StageOutcome(Stage.IK, "ok", first.seconds) and 0.02 <= first.seconds < 1.0
    assert second.status == "no_path" and type(second.status) is str and not second.ok
    assert log.failed


def test_a_block_that_raises_records_nothing():
    """An exception leaves the log as it was: a stage that did not finish has no outcome."""
    log = StageLog()
    with pytest.raises(ValueError), log.timed(Stage.SCENE):
        raise ValueError("boom")
    assert log.outcomes == () and not log.failed


def test_the_serialized_stage_keeps_the_trial_record_fields():
    """The trial record's stage entries: stage, status, seconds rounded to 0.1 ms, a message only when there is one."""
    assert StageOutcome(Stage.RELEASE, "ok", 0.123456).to_json() == {"stage": "release", "status": "ok",
                                                                      "seconds": 0.1235}
    assert StageOutcome("check_home", MotionStatus.NO_PATH, 1.0, "no way home").to_json() == {
        "stage": "check_home", "status": "no_path", "seconds": 1.0, "message": "no way home"}


def test_a_stage_outside_the_vocabulary_is_refused():
    """A misspelt stage name fails where it is made, not in a study report later."""
    with pytest.raises(ValueError, match="plan_aproach"):
        StageOutcome("plan_aproach", "ok", 0.0)


def test_the_place_outcome_reads_its_status_and_the_way_home_refusal_from_its_stages():
    """The first failed stage is the place's status; a failed check_home as the last stage is a refusal."""
    stages = (StageOutcome(Stage.IK, "ok", 0.1), StageOutcome(Stage.PLAN_APPROACH, "ok", 0.2),
              StageOutcome(Stage.CHECK_HOME, MotionStatus.NO_PATH, 0.3, "no way home"))
    outcome = PlaceOutcome("cube", (0.5, 0.0, 0.6), stages)
    assert outcome.status is MotionStatus.NO_PATH and not outcome.success
    assert outcome.refused_for_the_way_home
    assert outcome.stage(Stage.CHECK_HOME).message == "no way home" and outcome.stage(Stage.HOME) is None
    assert outcome.seconds == pytest.approx(0.6)


@pytest.mark.parametrize("stage", list(Stage))
def test_every_failed_stage_has_a_study_failure_category(stage: Stage):
    """Every stage of the vocabulary maps to one failure category of the study reports."""
    record = [StageOutcome(Stage.SCENE, "ok", 0.1).to_json(), StageOutcome(stage, "no_path", 0.1).to_json()]
    expected = ("disturbed" if stage is Stage.DISTURBANCE else stage.value if stage in PICK_STAGES
                else "no_reachable_place" if stage in REACH_STAGES
                else "planning" if stage in PLANNING_STAGES else "execution")
    if stage is Stage.DISTURBANCE:
        record[-1]["status"] = "disturbed"
    assert failure_stage_of(record) == expected
