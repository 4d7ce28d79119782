"""Studies whose subject starts on the table (`study make --pick`): the file, old files, and a replay that picks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from assistant.language.grammar import load_vocabulary
from assistant.motion.grasp import GraspSettings
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG
from assistant.scene.world import WORKSPACE
from assistant.stages import PICK_STAGES, Stage
from assistant.study.make import SEEN_SHARE, SPARE, MakeSettings, footprints, free_spot, make_study
from assistant.study.records import TrialRecord, failure_stage_of
from assistant.study.report import summarize
from assistant.study.study_file import StudyFileError, load_study, parse_study

VOCABULARY = load_vocabulary()
PAPER = Path(__file__).resolve().parents[1] / "studies" / "paper.json"


def _circle(name: str) -> float:
    """Radius of the circle around an object's catalog footprint, whatever its yaw."""
    x, y = CATALOG[name].size[:2]
    return 0.5 * math.hypot(x, y)


def _corners_inside_workspace(name: str, position: tuple[float, float], yaw: float) -> bool:
    sx, sy = CATALOG[name].size[:2]
    c, s = math.cos(yaw), math.sin(yaw)
    (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
    for u in (-0.5 * sx, 0.5 * sx):
        for v in (-0.5 * sy, 0.5 * sy):
            x, y = position[0] + c * u - s * v, position[1] + s * u + c * v
            if not (x_lo - 1e-9 <= x <= x_hi + 1e-9 and y_lo - 1e-9 <= y <= y_hi + 1e-9):
                return False
    return True


def test_make_pick_puts_each_subject_on_the_table_clear_of_everything(cli, tmp_path):
    """`study make --pick`: nothing is held, the subject (one the fingers fit around) stands in the workspace at a
    yaw of its own, its circle SPARE clear of the reference's, every distractor's and the room the relation keeps
    free; the file says so."""
    out = tmp_path / "pick.json"
    done = cli("study", "make", "--pick", "--participants", "2", "--trials", "4", "--seed", "3", "--out-file", out)
    assert done.returncode == 0, done.stderr
    assert "subjects on the table" in done.stderr
    data = json.loads(out.read_text())
    assert data["subject_start"] == "table" and data["made_by"]["subject_start"] == "table"
    assert "--pick" in data["made_by"]["command"]
    study = load_study(out)
    assert study.subject_start == "table" and len(study.trials()) == 8
    yaws = set()
    for _, trial in study.trials():
        scene = trial.scene
        assert scene.held is None
        names = [o.name for o in scene.objects]
        assert names[0] == trial.reference and names.count(trial.subject) == 1 and len(names) >= 4  # 2-3 distractors
        subject = next(o for o in scene.objects if o.name == trial.subject)
        yaws.add(round(subject.yaw, 3))
        assert _corners_inside_workspace(subject.name, subject.position, subject.yaw)
        for other in scene.objects:
            if other is not subject:
                gap = math.dist(subject.position, other.position) - _circle(subject.name) - _circle(other.name)
                assert gap >= SPARE - 1e-9, (trial.index, other.name, gap)
        if trial.relation not in (Relation.INSIDE, Relation.ON_TOP):
            spot = free_spot(trial.relation, scene.objects[0], trial.subject)
            room = 0.5 * max(CATALOG[trial.subject].size[:2]) + SPARE
            assert math.dist(subject.position, spot) >= _circle(subject.name) + room + SPARE - 1e-9
    assert len(yaws) == 8  # drawn, not fixed
    subjects = tuple({t.subject for _, t in study.trials()})
    sizes = footprints(subjects)  # each leaves the open fingers their clearance (an 8 cm mug does not)
    assert all(min(sizes[n]) <= 0.08 - GraspSettings().clearance + 1e-6 for n in subjects), sizes


def test_make_pick_keeps_each_subject_in_the_cameras_view():
    """The camera sees at least half of each subject among the others, in the settled world a replay builds;
    seed 1's eighth trial drew a ring hidden behind a box (23 pixels in view) and is drawn again."""
    study = make_study(MakeSettings(participants=1, trials=8, seed=1, pick=True), VOCABULARY)
    for trial in (study.participants[0].trials[0], study.participants[0].trials[7]):
        world = trial.scene.build()
        try:
            body = world.objects[trial.subject].body
            seen = int((world.render(trial.scene.viewpoint).segmentation == body).sum())
            for key in [k for k in world.objects if k != trial.subject]:
                world.remove_object(key)
            alone = int((world.render(trial.scene.viewpoint).segmentation == body).sum())
        finally:
            world.close()
        assert seen >= SEEN_SHARE * alone > 0, (trial.index, trial.subject, seen, alone)


def test_make_pick_is_deterministic_from_the_seed(cli, tmp_path):
    """The same seed writes the same file; another seed another one."""
    out = tmp_path / "pick.json"
    args = ["study", "make", "--pick", "--participants", "1", "--trials", "3", "--out-file", out]
    assert cli(*args, "--seed", "8").returncode == 0
    first = out.read_bytes()
    assert cli(*args, "--seed", "8").returncode == 0
    assert out.read_bytes() == first
    assert cli(*args, "--seed", "9").returncode == 0
    assert out.read_bytes() != first


def test_the_default_study_is_the_one_made_before_pick_existed():
    """Without --pick the draws are unchanged: the shipped study's first two participants (made with seed 2020
    before subjects could start on the table) come out again, trial for trial, and the file has no subject_start."""
    paper = json.loads(PAPER.read_text())
    study = make_study(MakeSettings(participants=2, trials=20, seed=2020), VOCABULARY)
    assert [p.to_json() for p in study.participants] == paper["participants"][:2]
    data = study.to_json()
    assert "subject_start" not in data and "subject_start" not in data["made_by"]
    assert study.subject_start == "gripper"
    assert all(t.scene.held == t.subject for _, t in study.trials())
    handed, picked = (make_study(MakeSettings(participants=1, trials=6, seed=2020, pick=pick), VOCABULARY)
                      for pick in (False, True))
    # the first participant's relations and voice come before any scene's draw: the same with --pick
    assert [t.relation for t in picked.participants[0].trials] == [t.relation for t in handed.participants[0].trials]
    assert picked.participants[0].voice == handed.participants[0].voice


def test_an_old_study_file_loads_with_its_subjects_in_the_gripper(pick_study):
    """A file without subject_start (the shipped one) reads as "gripper"; a pick study round-trips."""
    assert "subject_start" not in json.loads(PAPER.read_text())
    assert load_study(PAPER).subject_start == "gripper"
    pick = pick_study
    again = parse_study(pick.to_json())
    assert again.subject_start == "table" and again.to_text() == pick.to_text()


def _hand_over_another(data: dict) -> None:
    scene = data["participants"][0]["trials"][1]["scene"]
    scene["held"] = next(n for n in CATALOG if CATALOG[n].graspable and n not in [o["name"] for o in scene["objects"]])


@pytest.fixture(scope="module")
def pick_study():
    """One small pick study (1 participant, 2 trials, seed 5), made once: each test takes its own `to_json()`."""
    return make_study(MakeSettings(1, 2, 5, pick=True), VOCABULARY)


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(subject_start="floor"), "subject_start 'floor': choose one of gripper, table"),
    (_hand_over_another, "participants[0].trials[1].scene: holds the "),
    (lambda d: d["participants"][0]["trials"][0]["scene"]["objects"].pop(1),
     "participants[0].trials[0].scene: no "),
])
def test_a_pick_study_that_contradicts_itself_is_refused(pick_study, change, words):
    """subject_start "table" with a held object, or without the subject on the table, names the trial."""
    data = pick_study.to_json()
    change(data)
    with pytest.raises(StudyFileError, match=words.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        parse_study(data, where="s.json")


def test_replaying_a_contradicting_pick_study_is_exit_2_and_writes_nothing(pick_study, cli, tmp_path):
    """A pick study whose trial hands an object over is bad input: the message names the field, no folder."""
    data = pick_study.to_json()
    _hand_over_another(data)
    study = tmp_path / "s.json"
    study.write_text(json.dumps(data))
    done = cli("study", "replay", study, "--out", tmp_path / "r", "--heatmaps", "oracle")
    assert done.returncode == 2 and "subject_start is \"table\"" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "r").exists()


def _record(trial: int, success: bool, stages: list[tuple[str, str]], start: str = "table",
            stage: str | None = None) -> TrialRecord:
    stage_json = tuple({"stage": s, "status": status, "seconds": 0.1} for s, status in stages)
    failure = None if success else stage or failure_stage_of(stage_json)
    return TrialRecord(participant="P01", trial=trial, text="put the cube left of the box", relation="left",
                       subject="cube", reference="box", scene={}, speech_mode="text", robot="panda", heatmaps="oracle",
                       heatmap_model=None, success=success, likert=9 if success else None, rater="simulated",
                       failure_stage=failure, seconds=1.0, stages=stage_json, subject_start=start)


def test_pick_failures_are_their_own_stages_and_the_report_gives_pick_success():
    """A failed pick stage names the failure (not "execution", even when the arm went home after it);
    the report counts picks tried, picked and placed after a pick, next to the overall success."""
    pick_ok = [(s.value, "ok") for s in PICK_STAGES]
    records = [
        _record(0, True, [("scene", "ok"), *pick_ok, ("ik", "ok"), ("settle", "ok"), ("rating", "ok")]),
        _record(1, False, [("scene", "ok"), ("grasp_ik", "in_collision")]),
        _record(2, False, [("scene", "ok"), *pick_ok[:5], ("grasp_check", "grasp_missed"), ("plan_home", "no_path")]),
        _record(3, False, [("scene", "ok"), *pick_ok, ("ik", "ok"), ("settle", "ok"), ("rating", "ok")]),
        _record(4, False, [], stage="perception"),  # never got to the pick
        _record(5, False, [("scene", "ok")], stage="grasp_ik"),  # too wide to grasp: no stage ran
    ]
    assert [r.failure_stage for r in records] == [None, "grasp_ik", "grasp_check", "wrong_relation", "perception",
                                                  "grasp_ik"]
    assert [r.picked for r in records] == [True, False, False, True, False, False]
    report = summarize(records)
    assert report.failures["grasp_ik"] == 2 and report.failures["grasp_check"] == 1
    assert report.failures["execution"] == 0 and report.failures["planning"] == 0
    pick = report.pick.to_json()
    assert pick == {"trials": 6, "tried": 5, "picked": 2, "pick_success": 0.4, "placed": 1,
                    "placement_success_after_pick": 0.5}
    assert report.to_json()["pick"] == pick and round(report.success, 4) == round(1 / 6, 4)
    text = report.to_markdown()
    assert "picked 2/5 (0.40)" in text and "| grasp_check | 1 |" in text


def test_a_handed_over_study_report_has_no_pick_rows():
    """Old logs (no subject_start) read as handed over; their report has no pick summary and no pick rows."""
    old = _record(0, True, [("scene", "ok"), ("ik", "ok")], start="gripper").to_json()
    del old["subject_start"]
    record = TrialRecord.from_json(old)
    assert record.subject_start == "gripper"
    report = summarize([record])
    assert report.pick is None and "pick" not in report.to_json()
    assert "grasp_ik" not in report.to_markdown()


@pytest.mark.slow
def test_a_pick_study_replay_picks_then_places_every_trial(cli, tmp_path):
    """`study make --pick` then `study replay` (text, oracle maps): every trial's stages run the whole pick
    (grasp_ik .. lift_check) before the place's (ik .. settle), and the report's pick summary says so."""
    study = tmp_path / "pick.json"
    assert cli("study", "make", "--pick", "--participants", "1", "--trials", "3", "--seed", "1",
               "--out-file", study).returncode == 0
    out = tmp_path / "replay"
    done = cli("study", "replay", study, "--out", out, "--heatmaps", "oracle", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.splitlines()[-1])
    assert summary["total"] == 3 and summary["pick"]["tried"] == 3
    records = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(records) == 3
    for record in records:
        assert record["subject_start"] == "table"
        names = [s["stage"] for s in record["stages"]]
        assert [n for n in names if n in PICK_STAGES] == [s.value for s in PICK_STAGES], names
        assert names.index(Stage.LIFT_CHECK) < names.index(Stage.IK) < names.index(Stage.SETTLE), names
        assert all(s["status"] == "ok" for s in record["stages"] if s["stage"] in PICK_STAGES), record["stages"]
    report = cli("study", "report", out, "--json")
    assert report.returncode == 0, report.stderr
    pick = json.loads(report.stdout.splitlines()[-1])["pick"]
    assert pick["picked"] == pick["tried"] == 3
    assert summary["pick"] == pick


def test_a_spoken_pick_trial_listens_for_the_graspable_objects_on_the_table():
    """With subjects on the table, the recognizer listens for those the gripper can take there as the subject (a
    handed-over study: the held one), and for every object there as the reference."""
    from assistant.study.replay import listening_for

    trial = make_study(MakeSettings(1, 1, 5, pick=True), VOCABULARY).participants[0].trials[0]
    names = {o.name for o in trial.scene.objects}
    context = listening_for(trial.scene, "table")
    assert trial.subject in context.subjects and context.subjects == {n for n in names if CATALOG[n].graspable}
    assert context.references == names
    handed = make_study(MakeSettings(1, 1, 5), VOCABULARY).participants[0].trials[0]
    assert listening_for(handed.scene).subjects == {handed.subject}
