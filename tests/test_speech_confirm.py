"""The confirm band: a clear instruction heard with a confidence between the refusing and the acting threshold is
asked back, not carried out nor refused; "yes" carries it out, "no" moves nothing; below the band it is refused as
before. Real PocketSphinx on espeak-ng speech synthesized here."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from assistant.language.context import SceneContext
from assistant.language.grammar import compile_jsgf, load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG
from assistant.session.speaker import espeak_path, synthesize
from assistant.speech.holdout import decide, figures
from assistant.speech.evaluation import Outcome
from assistant.speech.audio import read_wav
from assistant.speech.manifest import Recording, load_manifest
from assistant.speech.pocketsphinx_engine import PocketSphinxRecognizer
from assistant.speech.thresholds import Thresholds, in_confirm_band
from assistant.speech.recognizer import Recognition
from assistant.speech.understanding import ANSWER_LIMITS, Heard, understand

needs_espeak = pytest.mark.skipif(espeak_path() is None, reason="espeak-ng is not installed")
TEXT = "put the can on top of the plate"
SESSION_CONTEXT = SceneContext(frozenset(n for n, t in CATALOG.items() if t.graspable),
                               frozenset(["box", "bowl", "book", "plate", "can"]), controls=True)
"""What `assistant session` listens for in the default scene (`Session.listening_context`)."""
HUMAN = Path(__file__).resolve().parents[1] / "recordings" / "human_regression"
BELOW = "put the can in the bowl"
"""Clear espeak-ng speech decoded right, but at a confidence below the band (0.75 in that context)."""


@pytest.fixture(scope="module")
def parser() -> Parser:
    return Parser(load_vocabulary())


@pytest.fixture(scope="module")
def recognizer(parser: Parser) -> PocketSphinxRecognizer:
    return PocketSphinxRecognizer(parser.vocabulary)


def test_the_band_lies_below_the_acting_threshold_and_every_other_check_still_refuses():
    shipped = Thresholds()
    assert shipped.confirm_confidence < shipped.min_confidence
    middle = (shipped.confirm_confidence + shipped.min_confidence) / 2
    verified = shipped.min_speech_margin + 1.0
    assert in_confirm_band(middle, 0.1, None, TEXT, shipped)
    assert not in_confirm_band(shipped.min_confidence, 0.1, None, TEXT, shipped, verified)  # acted on: nothing to ask
    assert not in_confirm_band(shipped.confirm_confidence - 0.01, 0.1, None, TEXT, shipped)  # refused
    assert not in_confirm_band(middle, shipped.max_inner_pause_seconds + 0.5, None, TEXT, shipped)  # inner pause
    assert not in_confirm_band(middle, 0.1, None, TEXT, replace(shipped, confirm_confidence=shipped.min_confidence))


def test_a_confident_decode_that_fails_verification_is_asked_back_not_acted_on():
    """The flat phone loop doubts the words: above the acting confidence the decode is asked back; with the band
    closed it is refused; the band itself never needs the verification."""
    shipped = Thresholds()
    weak = shipped.min_speech_margin - 1.0
    assert in_confirm_band(0.97, 0.1, None, TEXT, shipped, weak)
    assert in_confirm_band(0.97, 0.1, None, TEXT, shipped, None)  # not measured: asked, never acted on
    assert not in_confirm_band(0.97, 0.1, None, TEXT, replace(shipped, confirm_confidence=shipped.min_confidence), weak)
    assert shipped.lenient.min_speech_margin == -math.inf and shipped.lenient.min_confidence == shipped.confirm_confidence


def test_a_reading_fitted_into_an_instruction_is_asked_back_not_carried_out(recognizer, parser):
    """Real human speech: a 6 s LibriVox sentence ("had he married a more amiable woman ...") that the grammar decode
    hears as an instruction above the acting confidence, in the 4-object scene `bench asr` draws for it; its words
    fit the audio far worse than free phones do (about -3 per frame), so it is asked back, and nothing moves."""
    recording = load_manifest(HUMAN)[0]
    context = SceneContext.restricted(["block"], ["ball", "book", "domino", "tray"])
    heard = understand(read_wav(recording.path), recognizer, parser, context)
    r = heard.recognition
    assert r is not None and r.transcript == "can you move a block in the ball for me please"
    assert r.confidence >= recognizer.thresholds.min_confidence  # the confidence alone would act on it
    assert r.speech_margin is not None and r.speech_margin < recognizer.thresholds.min_speech_margin
    assert not heard.ok and heard.unsure is not None and "free phones" in r.rejection


def test_a_decode_in_the_band_counts_as_asked_back_never_as_a_wrong_move(parser: Parser, tmp_path: Path):
    """`bench asr`'s re-decision: asked back right is confirmed, asked back wrong is no wrong move, a negative
    asked back is still not acted on."""
    shipped = Thresholds()
    middle = round((shipped.confirm_confidence + shipped.min_confidence) / 2, 4)
    said = Instruction("can", "plate", Relation.ON_TOP, TEXT)

    def outcome(transcript: str, expected: Instruction | None) -> Outcome:
        r = Recognition(transcript, middle, "pocketsphinx", 0.1, 2.0, rejection="low confidence",
                        inner_pause_seconds=0.0, unsure=True)
        return Outcome(Recording(tmp_path / "x.wav", TEXT, expected, "en-us", None, None), Heard(r, None, None, 0.1), None, 2.0)

    right, wrong, negative = (outcome(TEXT, said), outcome("put the can on top of the book", said),
                              outcome(TEXT, None))
    assert decide(right, shipped, parser).asked_right and not decide(right, shipped, parser).accepted
    f = figures([right, wrong, negative], shipped, parser)
    assert (f["accepted_right"], f["accepted_wrong"], f["confirmed"], f["asked_wrong"], f["refused"]) == (0, 0, 1, 1, 0)
    assert f["negatives_refused"] == 1 and f["negatives_asked"] == 1
    no_band = figures([right, wrong], replace(shipped, confirm_confidence=shipped.min_confidence), parser)
    assert (no_band["confirmed"], no_band["asked_wrong"], no_band["refused"]) == (0, 0, 2)


@needs_espeak
def test_a_clear_utterance_in_the_band_is_asked_back_and_below_it_refused(recognizer, parser, tmp_path: Path):
    audio = synthesize(TEXT, tmp_path / "can.wav")
    heard = understand(audio, recognizer, parser, SESSION_CONTEXT)
    r = heard.recognition
    assert r is not None and r.transcript == TEXT
    thresholds = recognizer.thresholds
    assert thresholds.confirm_confidence <= r.confidence < thresholds.min_confidence, r.confidence
    assert not heard.ok and r.unsure and not r.accepted  # not acted on by a caller that does not ask
    assert heard.unsure is not None and heard.unsure.instruction.subject == "can"
    assert (heard.unsure.instruction.reference, heard.unsure.instruction.relation) == ("plate", Relation.ON_TOP)
    assert heard.unsure.question() == f"Did you say: {TEXT}? Please say yes or no."
    below = understand(synthesize(BELOW, tmp_path / "bowl.wav"), recognizer, parser, SESSION_CONTEXT)
    assert below.recognition is not None and below.recognition.confidence < thresholds.confirm_confidence
    assert not below.ok and below.unsure is None and not below.recognition.unsure
    assert "low confidence" in str(below.error) and "please repeat" in str(below.error)  # refused as before
    # without a band (its floor at the acting threshold) the clear utterance is refused as before, too
    no_band = PocketSphinxRecognizer(parser.vocabulary, replace(recognizer.config, confirm_confidence=thresholds.min_confidence))
    refused = understand(audio, no_band, parser, SESSION_CONTEXT)
    assert not refused.ok and refused.unsure is None and "low confidence" in str(refused.error)


@needs_espeak
def test_the_answer_grammar_hears_yes_and_no_and_no_instruction(recognizer, parser, tmp_path: Path):
    jsgf = compile_jsgf(parser.vocabulary, SceneContext(answers=True))
    assert "yes" in jsgf and "cancel" in jsgf and "plate" not in jsgf and "undo" not in jsgf
    answers = SceneContext(answers=True)
    for word, speed in (("yes", 130), ("no", 130), ("yes", 200)):  # a quick "yes" is shorter than any instruction
        audio = synthesize(word, tmp_path / f"{word}{speed}.wav", speed=speed)
        heard = understand(audio, recognizer, parser, answers, ANSWER_LIMITS)
        assert heard.recognition is not None and heard.recognition.transcript == word, (word, speed, heard.error)
    instruction = understand(synthesize(TEXT, tmp_path / "again.wav"), recognizer, parser, answers, ANSWER_LIMITS)
    assert instruction.recognition is None or instruction.recognition.transcript != "yes"


@pytest.mark.slow
@needs_espeak
def test_a_session_asks_back_carries_out_on_yes_and_moves_nothing_on_no(recognizer, parser, tmp_path: Path):
    import time

    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import Utterance

    def spoken(text: str, name: str) -> Utterance:
        return Utterance(None, synthesize(text, tmp_path / f"{name}.wav"), "espeak-ng", time.perf_counter())

    with Workspace(default_scene(), "default", "panda") as workspace:
        provider, _ = make_provider("oracle", workspace.world)
        session = Session(workspace, SessionSettings(heatmaps="oracle"), provider, parser, recognizer)
        before = session.table()
        asked = session.handle(spoken(TEXT, "1"))
        assert asked["status"] == "asked_back" and not asked["moved"], asked["reply"]
        assert asked["reply"] == f"Did you say: {TEXT}? Please say yes or no."
        declined = session.handle(spoken("no", "2"))
        assert declined["status"] == "declined" and not declined["moved"]
        assert declined["reply"] == "All right, please say it again."
        assert session.table() == before and workspace.robot.held is None
        assert session.handle(spoken(TEXT, "3"))["status"] == "asked_back"
        done = session.handle(spoken("yes", "4"))
        assert done.get("confirmed") and done["moved"] and done["success"], done["reply"]
        assert done["instruction"]["subject"] == "can" and done["instruction"]["reference"] == "plate"


@needs_espeak
def test_a_replayed_participant_answers_what_is_asked_back_truthfully(recognizer, parser, tmp_path: Path):
    """`study replay --speech audio`: an instruction asked back is confirmed by the participant's own "yes" (in
    their voice, at their speed) and taken at that try; the try records that it was asked back."""
    from assistant.study.make import MakeSettings, make_study
    from assistant.study.replay import _hear

    study = make_study(MakeSettings(participants=1, trials=3, seed=7), parser.vocabulary)
    asked = []
    for participant, trial in study.trials():
        instruction, tries, _ = _hear(participant, trial, 0, parser, recognizer, tmp_path)
        for t in tries:
            if t.asked_back:
                asked.append((trial, instruction, t))
    assert asked, "none of the three phrasings was asked back"
    for trial, instruction, t in asked:
        said = parser.parse(t.transcript)
        right = (said.subject, said.reference, said.relation) == (trial.subject, trial.reference, trial.relation)
        assert t.answer == ("yes" if right else "no")
        assert t.confirmed == t.accepted and (not t.confirmed or instruction == said)
    assert any(t.confirmed for _, _, t in asked)  # a clear "yes" in the participant's voice is heard as yes


def test_a_grammar_with_referring_words_is_decided_by_its_own_thresholds(recognizer):
    """The optional words that tell look-alikes apart lower every path's confidence, so such a grammar has its own,
    lower, calibrated thresholds; an adapted model keeps its card's threshold in every grammar."""
    from assistant.speech.adaptation import AdaptedModel
    from assistant.speech.pocketsphinx_engine import REFERRING_THRESHOLDS, PocketSphinxConfig

    plain = SceneContext.restricted(["ball"], ["mug", "box"])
    assert recognizer.thresholds_for(plain) == recognizer.thresholds == Thresholds()
    assert recognizer.thresholds_for(replace(plain, referring=True)) == REFERRING_THRESHOLDS
    assert REFERRING_THRESHOLDS.min_confidence < Thresholds().min_confidence and REFERRING_THRESHOLDS.band_open
    model = AdaptedModel(Path("m"), "map", 100, 300.0, 0.92, 0.909, 10, "2026-12-17", "")
    assert model.recognizer_config(PocketSphinxConfig()).referring_thresholds is None


def test_bench_asr_hears_referring_words_only_in_a_scene(cli):
    done = cli("bench", "asr", "--referring")
    assert done.returncode == 2 and "add --scene-objects N" in done.stderr and "Traceback" not in done.stderr
