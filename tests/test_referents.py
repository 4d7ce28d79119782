"""Which mug: descriptions resolved from the camera, questions when the words fit several objects or none."""

from __future__ import annotations

import json

import numpy as np
import pytest

from assistant.language import Parser, load_vocabulary
from assistant.perception.color_names import FOCAL_COLORS, color_name
from assistant.perception.referents import Clarification, Referent, answer, resolve
from assistant.pipeline.referring import ClarificationNeeded, resolve_slots
from assistant.pipeline.scene_knowledge import scene_model
from assistant.scene.scene_file import parse_scene
from assistant.scene.sensing import SensorSettings, sense, specular_bodies

THREE_MUGS = {
    "objects": [
        {"name": "mug", "id": "cup_a", "position": [0.42, 0.16], "color": [0.8, 0.12, 0.12]},
        {"name": "mug", "id": "cup_b", "position": [0.45, 0.0], "color": [0.15, 0.3, 0.8]},
        {"name": "mug", "id": "cup_c", "position": [0.42, -0.16], "color": [0.94, 0.94, 0.93]},
        {"name": "plate", "position": [0.58, -0.2]},
        {"name": "bowl", "position": [0.62, 0.12], "scale": [1.2, 1.2, 1.0]},
    ],
    "tablecloth": "oak",
}
"""Red, blue and white mugs left to right as the camera sees them (+y is the camera's left), a plate behind the
white one, and the mugs' ids telling nothing of their colour."""


@pytest.fixture(scope="module")
def three_mugs():
    spec = parse_scene(THREE_MUGS)
    with spec.build() as world:
        observation = sense(world.render(spec.viewpoint), SensorSettings(), 0, specular_bodies(world))
        yield scene_model(world, observation, "perceived"), observation


@pytest.fixture(scope="module")
def parser():
    return Parser(load_vocabulary())


def outcome(parser, three_mugs, text):
    scene, observation = three_mugs
    return resolve(parser.parse(text), scene, observation)


@pytest.mark.parametrize("text, meant", [
    ("put the ball left of the red mug", "cup_a"), ("put the ball left of the blue cup", "cup_b"),
    ("put the ball left of the white mug", "cup_c"), ("put the ball left of the leftmost mug", "cup_a"),
    ("put the ball left of the mug on the right", "cup_c"), ("put the ball left of the mug in the middle", "cup_b"),
    ("put the ball in front of the mug next to the plate", "cup_c"), ("put the cube behind the bowl", "bowl"),
])
def test_a_unique_description_picks_its_object_from_the_camera(parser, three_mugs, text, meant):
    result = outcome(parser, three_mugs, text)
    assert isinstance(result, Referent) and result.object_id == meant


def test_a_bare_type_with_three_of_it_asks_which_naming_each_by_colour(parser, three_mugs):
    question = outcome(parser, three_mugs, "put the ball left of the mug")
    assert isinstance(question, Clarification) and question.reason == "ambiguous"
    assert question.question == "Which mug: the red one, the blue one or the white one?"
    assert [c.object_id for c in question.candidates] == ["cup_a", "cup_b", "cup_c"]
    for text, meant in [("the blue one", "cup_b"), ("the first", "cup_a"), ("the last one", "cup_c"),
                        ("the one on the left", "cup_a"), ("the white mug please", "cup_c")]:
        picked = answer(question, text)
        assert isinstance(picked, Referent) and picked.object_id == meant, text


def test_a_colour_that_fits_no_mug_is_asked_about_never_guessed(parser, three_mugs):
    question = outcome(parser, three_mugs, "put the ball left of the purple mug")
    assert isinstance(question, Clarification) and question.reason == "no_match"
    assert question.question.startswith("I don't see a purple mug; I see a red mug, a blue mug and a white mug.")
    assert len(question.candidates) == 3


def test_a_type_not_in_view_names_what_is(parser, three_mugs):
    question = outcome(parser, three_mugs, "put the ball on the box")
    assert isinstance(question, Clarification) and question.reason == "absent" and not question.candidates
    assert question.question == "I don't see a box; I see three mugs, a bowl and a plate."
    assert isinstance(answer(question, "the plate"), Referent)


def test_an_answer_that_narrows_but_does_not_decide_asks_again(parser, three_mugs):
    """"the big one" among mugs of one size: still three to choose from, asked again, never guessed."""
    question = outcome(parser, three_mugs, "put the ball left of the mug")
    again = answer(question, "the big one")
    assert isinstance(again, Clarification) and len(again.candidates) == 3


def test_the_run_stage_raises_a_question_with_exit_code_8(parser, three_mugs):
    scene, observation = three_mugs
    with pytest.raises(ClarificationNeeded) as info:
        resolve_slots(parser.parse("put the ball left of the mug"), scene, observation, held="ball", pick=False)
    assert info.value.exit_code == 8 and "Which mug" in str(info.value) and "Nothing was moved" in str(info.value)
    assert resolve_slots(parser.parse("put the ball left of the mug"), scene, observation, held="ball", pick=False,
                         reference_id="cup_b") == ("ball", "cup_b")


@pytest.mark.parametrize("term", list(FOCAL_COLORS))
def test_each_focal_colour_lit_by_the_ambient_light_reads_as_its_term(term):
    """A face of the focal colour seen under the camera's exposure, with a highlight and a shadow, is named by it."""
    from assistant.perception.color_names import EXPOSURE

    face = np.clip(np.array(FOCAL_COLORS[term], float) * EXPOSURE, 0, 255)
    pixels = np.concatenate([np.tile(face, (60, 1)), np.tile(np.minimum(face * 1.8, 255), (30, 1)),
                             np.tile(face * 0.5, (10, 1))]).astype(np.uint8)
    assert color_name(pixels) == term


@pytest.mark.slow
def test_assistant_run_stops_with_the_question_and_moves_nothing(cli, tmp_path):
    """Two mugs and "the mug": exit 8, the question names both, and no trial is carried out."""
    scene = tmp_path / "two_mugs.json"
    scene.write_text(json.dumps({"objects": THREE_MUGS["objects"][:2] + THREE_MUGS["objects"][3:4]}))
    result = cli("run", "--scene", scene, "--text", "put the ball left of the mug", "--heatmaps", "uniform",
                 "--out", tmp_path / "out")
    assert result.returncode == 8
    assert "Which mug: the red one or the blue one?" in result.stderr and "Nothing was moved" in result.stderr
    assert not (tmp_path / "out" / "after.png").exists()


@pytest.mark.slow
def test_scene_show_numbers_the_candidates_of_an_instruction(cli, tmp_path):
    """`scene show --text`: the question, and the candidates numbered in its order (the image in docs/referring.md)."""
    scene = tmp_path / "mugs.json"
    scene.write_text(json.dumps(THREE_MUGS))
    result = cli("scene", "show", "--scene", scene, "--text", "put the ball left of the mug", "--figure",
                 tmp_path / "which.png", "--json")
    assert result.returncode == 0, result.stderr
    referring = json.loads(result.stdout)["referring"]
    assert referring["said"] == "Which mug: the red one, the blue one or the white one?"
    assert [c["object"] for c in referring["candidates"]] == ["cup_a", "cup_b", "cup_c"]
    assert (tmp_path / "which.png").stat().st_size > 0
    chosen = cli("scene", "show", "--scene", scene, "--text", "put the ball left of the white cup", "--figure",
                 tmp_path / "white.png", "--json")
    assert json.loads(chosen.stdout)["referring"]["said"] == "the white mug: cup_c"


def test_run_listens_for_referring_words_only_where_a_type_appears_twice():
    from assistant.pipeline.run import default_scene, listening_context

    assert listening_context(parse_scene(THREE_MUGS)).referring
    assert not listening_context(default_scene()).referring


def test_look_alikes_nothing_tells_apart_are_offered_by_distinct_ordinals():
    """Four mugs alike in colour, size and place: each is named by its place in the question, and no two alike."""
    from assistant.perception.referents import ObjectFacts, _labels

    pool = [ObjectFacts(f"mug_{i}", "mug", {"red": 1.0}, 0.001, 0.0, 0.5) for i in range(4)]
    phrases = [candidate.label.phrase("mug") for candidate in _labels(pool)]
    assert len(set(phrases)) == 4, phrases
    assert phrases[3] == "the fourth mug"


def test_eval_referring_resolves_every_unique_description_and_asks_about_the_rest(cli):
    """Three generated scenes of look-alikes, typed: every description that fits one object picks it, the bare
    type and a colour nobody has are each asked about, and nothing is chosen that was not meant; the figures add
    up over the categories."""
    result = cli("eval", "referring", "--scenes", "3", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    categories = report["by_category"]
    assert set(categories) == {"unique", "ambiguous", "no_fit"}
    assert categories["unique"]["referent_accuracy"] == 1.0 and categories["unique"]["questions_per_instruction"] == 0
    for asked in ("ambiguous", "no_fit"):
        assert categories[asked]["instructions"] > 0 and categories[asked]["questions_per_instruction"] == 1.0
    assert report["all"]["wrong_moves"] == 0 and report["failures"] == []
    assert report["all"]["instructions"] == sum(c["instructions"] for c in categories.values())
    assert {key.split(":")[0] for key in report["by_attribute"]} == set(categories)
    text = cli("eval", "referring", "--scenes", "1")
    assert text.returncode == 0 and "wrong moves" in text.stdout.lower()


@pytest.mark.slow
def test_eval_referring_by_speech_hears_each_description_through_the_scenes_grammar(cli):
    """One scene said by espeak-ng and heard by the default engine: every instruction is accounted for (resolved, asked
    about or not understood), and no object is moved on a guess about an ambiguous one."""
    result = cli("eval", "referring", "--scenes", "1", "--speech", "audio", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["input"] != "typed text" and report["all"]["instructions"] > 0
    for asked in ("ambiguous", "no_fit"):
        assert report["by_category"][asked]["wrong_moves"] == 0
    assert 0.0 <= report["all"]["asked_back_per_instruction"] <= 1.0  # "Did you say ...?", answered truthfully


def test_eval_referring_says_a_voice_only_aloud(cli):
    done = cli("eval", "referring", "--scenes", "1", "--voice", "festival-slt")
    assert done.returncode == 2 and "add --speech audio" in done.stderr and "Traceback" not in done.stderr
    wrong = cli("eval", "referring", "--scenes", "1", "--speech", "audio", "--voice", "flite")
    assert wrong.returncode == 2 and "festival-slt" in wrong.stderr
