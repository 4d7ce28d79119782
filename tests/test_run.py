"""`assistant run`: the whole pipeline from an instruction to a rated placement by the panda."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.pipeline.run import (
    RunRequest,
    SceneMismatchError,
    default_scene,
    held_object_for,
    listening_context,
    run_instruction,
)
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG
from assistant.scene.scene_file import parse_scene

PARSER = Parser(load_vocabulary())

ONE_PER_RELATION = {
    Relation.INSIDE: "put the duck into the bowl",
    Relation.LEFT: "place the ball left of the box",
    Relation.RIGHT: "place the mug to the right of the box",
    Relation.IN_FRONT: "put the sponge in front of the plate",
    Relation.BEHIND: "place the apple behind the can",
    Relation.ON_TOP: "place the cube on top of the book",
}


def test_the_held_object_follows_the_instruction_or_the_scene():
    """The subject goes into the gripper unless the scene says what is held; mismatches are refused by name."""
    scene = default_scene()
    assert held_object_for(PARSER.parse("place the mug right of the box"), scene) == "mug"
    with pytest.raises(SceneMismatchError, match="no tray on the table"):
        held_object_for(PARSER.parse("place the mug right of the tray"), scene)
    with pytest.raises(SceneMismatchError, match="the box stands on the table"):
        held_object_for(PARSER.parse("place the box left of the bowl"), scene)
    with pytest.raises(SceneMismatchError, match="cannot hold the basket"):
        held_object_for(PARSER.parse("place the basket left of the bowl"), scene)
    holding = parse_scene({"objects": [{"name": "box", "position": [0.5, 0.0]}], "held": "duck"})
    with pytest.raises(SceneMismatchError, match='holds the duck, not the mug; say "place the duck'):
        held_object_for(PARSER.parse("place the mug right of the box"), holding)


def test_the_listening_context_is_what_held_object_for_accepts():
    """Spoken instructions are listened for in the scene: references on the table; the subject the held
    object, or (none held) any graspable object that is not on the table."""
    scene = default_scene()
    context = listening_context(scene)
    assert context.references == {o.name for o in scene.objects}
    assert "mug" in context.subjects and "box" not in context.subjects and "basket" not in context.subjects
    for subject in context.subjects & set(PARSER.vocabulary.objects):  # each nameable one is handed over or picked
        reference = sorted(context.references - {subject})[0]
        instruction = PARSER.parse(f"place the {subject} left of the {reference}")
        if subject in context.references:
            assert CATALOG[subject].graspable  # on the table: `run` picks it (`subject_plan`)
        else:
            assert held_object_for(instruction, scene) == subject
    holding = parse_scene({"objects": [{"name": "box", "position": [0.5, 0.0]}], "held": "duck"})
    assert listening_context(holding).subjects == {"duck"}


@pytest.mark.slow
@pytest.mark.parametrize("relation", list(Relation))
def test_one_place_per_relation_with_the_oracle_heatmaps(relation: Relation, tmp_path: Path):
    """The panda carries out an instruction of every relation on the default scene, and the oracle confirms it."""
    instruction = PARSER.parse(ONE_PER_RELATION[relation])
    trial = run_instruction(RunRequest(instruction, default_scene(), "default", heatmaps="oracle", out=tmp_path))
    record = trial.to_json()
    assert record["relation"] == relation.value
    assert record["status"] == "ok", record["stages"]
    assert record["success"] and record["rating"]["score"] > 0.5
    assert 6 <= record["likert"] <= 10
    x, y, _ = record["target"]
    fx, fy, _ = record["final_position"]
    assert abs(fx - x) < 0.02 and abs(fy - y) < 0.02, "the object rests where it was put"
    for name in ("before.png", "heatmap.png", "after.png", "trial.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "trial.json").read_text()) == record


@pytest.mark.slow
def test_readme_instruction_works_from_the_command_line(tmp_path: Path, cli):
    """`assistant run --text "place the mug to the right of the box" --json` succeeds on the default scene."""
    result = cli("run", "--text", "place the mug to the right of the box", "--json", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert (record["subject"], record["reference"], record["relation"]) == ("mug", "box", "right")
    assert record["success"] is True
    assert (tmp_path / "heatmap.png").exists()


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (("--text", "place the spoon left of the box"), 5, "unknown object 'spoon'"),
        (("--text", "hello robot"), 5, "please repeat"),
        pytest.param(("--text", "place the mug left of the tray"), 8, "no tray on the table",
                     marks=pytest.mark.slow),  # builds and perceives the scene
        pytest.param(("--text", "place the duck inside the book", "--heatmaps", "oracle"), 9,
                     "no place inside the book", marks=pytest.mark.slow),
        (("--text", "place the mug left of the box", "--scene", "missing.json"), 2, "does not exist"),
        (("--wav", "missing.wav"), 2, "missing.wav"),
        (("--text", "place the mug left of the box", "--heatmaps", "model", "--spatial-weights", "none.pt"), 2,
         "Spatial-RelNet checkpoint none.pt does not exist; train one with: assistant train spatial"),
    ],
)
def test_expected_failures_print_one_line_and_exit_non_zero(args, code, message, cli):
    """Not understood, object not in the scene, impossible relation, bad files: one line, a distinct exit code."""
    result = cli("run", *args)
    assert result.returncode == code, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("assistant: error")]
    assert len(errors) == 1


@pytest.mark.slow
def test_a_person_can_rate_the_placement(tmp_path: Path, cli):
    """With --rate the person's Likert score and success verdict replace the simulated rater's."""
    result = cli("run", "--text", "put the duck into the bowl", "--rate", "--json", stdin="11\n4\nn\n")
    record = json.loads(result.stdout)
    assert record["rating"]["rater"] == "human"
    assert record["likert"] == 4 and record["success"] is False
    assert result.returncode == 7, "a placement the person calls a failure exits 7"
    assert "please answer as asked" in result.stderr


@pytest.mark.slow
def test_a_spoken_instruction_from_the_readme_is_carried_out(cli):
    """`assistant run --wav recordings/pos_069.wav` hears "sponge on top of box" and places it."""
    result = cli("run", "--wav", "recordings/pos_069.wav", "--json")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert (record["subject"], record["relation"], record["reference"]) == ("sponge", "on_top", "box")
    assert record["transcript"] and record["success"] is True
    assert "listening for subject:" in result.stderr


@pytest.mark.slow
def test_eval_placement_and_bench_plan_report_json(cli):
    """`eval placement` scores seeded tasks per relation; `bench plan` reports IK, planning and text-to-release medians."""
    result = cli("eval", "placement", "--scenes", "2", "--heatmaps", "oracle", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["trials"] == 2 and set(report["per_relation"]) == {"inside", "left"}
    assert [r["seed"] for r in report["results"]] == [0, 1]
    bench = cli("bench", "plan", "--repeats", "2", "--scenes", "1", "--json")
    assert bench.returncode == 0, bench.stderr
    numbers = json.loads(bench.stdout)
    assert numbers["trials"] == 2 and numbers["ik_solve_ms_median"] > 0
    assert numbers["end_to_end_text_to_release_s_median"] is None or numbers["end_to_end_text_to_release_s_median"] > 0


@pytest.mark.parametrize("display", [":987", None])
def test_gui_without_a_display_fails_in_seconds(display, monkeypatch, capsys):
    """`run --gui` with DISPLAY naming no X server (or unset) exits 6 at once, instead of PyBullet waiting forever."""
    import time

    from assistant.cli import build_parser, main

    build_parser()  # the first build imports every command's modules: not what is timed
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    started = time.monotonic()
    code = main(["run", "--text", "put the mug left of the bowl", "--heatmaps", "oracle", "--gui"])
    assert code == 6 and time.monotonic() - started < 10
    error = capsys.readouterr().err
    assert "--gui" in error and "xvfb-run" in error and "Traceback" not in error


@pytest.mark.parametrize("heatmaps", ["auto", "model"])
def test_named_weights_that_do_not_load_stop_the_run(heatmaps, tmp_path, capsys):
    """A damaged or mistyped --spatial-weights is exit 2 before any work, under auto too: never a run on the
    oracle that looks like one on the model. The message is one short line naming the option."""
    from assistant.cli import main

    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(b"not a checkpoint")
    for weights, words in ((damaged, "damaged.pt is not a readable checkpoint (UnpicklingError); give a file written"),
                           (tmp_path, "is a folder; give the weights file in it"),
                           (tmp_path / "typo.pt", "typo.pt does not exist")):
        code = main(["run", "--text", "put the mug left of the bowl", "--heatmaps", heatmaps,
                     "--spatial-weights", str(weights)])
        err = capsys.readouterr().err
        assert code == 2 and f"--spatial-weights{' ' if weights == tmp_path else ': '}" in err and words in err
        assert "using the oracle" not in err and len(err) < 400


def test_a_run_that_finds_no_place_still_writes_its_record(tmp_path, capsys):
    """Exit 9 (no place inside the book) with --json and --out: the record is printed and kept in trial.json."""
    from assistant.cli import main

    code = main(["run", "--text", "place the duck inside the book", "--heatmaps", "oracle", "--json",
                 "--out", str(tmp_path)])
    captured = capsys.readouterr()
    record = json.loads(captured.out)
    assert code == 9 and "no place inside the book" in captured.err
    assert (record["status"], record["success"], record["exit_code"], record["relation"]) == \
        ("no_placement", False, 9, "inside")
    assert json.loads((tmp_path / "trial.json").read_text()) == record


@pytest.mark.slow
def test_run_picks_a_subject_that_stands_on_the_table():
    """The can stands on the table in the default scene: the arm picks it (grasp felt before the lift), then
    places it; the trial records the pick's stages before the place's."""
    trial = run_instruction(RunRequest(PARSER.parse("put the can on top of the plate"), default_scene(), "default",
                                       heatmaps="oracle"))
    record = trial.to_json()
    names = [s["stage"] for s in record["stages"]]
    assert names.index("grasp_check") < names.index("lift_check") < names.index("approach") < names.index("release")
    assert record["status"] == "ok" and record["success"], record["stages"]

