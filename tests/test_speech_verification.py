"""Verification of a grammar decode against a flat phone loop: the whole utterance and each object word."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from assistant.cli import main
from assistant.language.grammar import load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.relation import Relation
from assistant.speech.audio import read_wav
from assistant.speech.evaluation import Outcome, simulated_scene
from assistant.speech.holdout import SPEECH_MARGINS, calibrate, decide, figures
from assistant.speech.manifest import Recording, load_manifest
from assistant.speech.thresholds import Thresholds, rejection_reason
from assistant.speech.recognizer import Recognition, WordCheck
from assistant.speech.understanding import Heard

REGRESSION = Path(__file__).resolve().parents[1] / "recordings" / "voices_regression"


@pytest.fixture(scope="module")
def verifying():
    """The shipped recognizer with both verifications measured (thresholds far below any real margin) on whatever
    would be acted on from the lowest confidence `bench asr --hold-out` calibrates over (no confirm band)."""
    from assistant.speech.holdout import MEASURING
    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer

    return PocketSphinxRecognizer(load_vocabulary(), PocketSphinxConfig(
        min_confidence=MEASURING.min_confidence, min_speech_margin=-1e9, min_object_margin=-1e9))


def _heard_in_its_bench_scene(recognizer, name: str) -> Recognition:
    """Decode one regression file in the 4-object scene `bench asr --scene-objects 4` hears it in."""
    recordings = load_manifest(REGRESSION)
    index = next(i for i, r in enumerate(recordings) if r.path.name == name)
    objects = sorted(load_vocabulary().objects)
    context = simulated_scene(index, recordings[index], objects, 4)
    return recognizer.recognize(read_wav(recordings[index].path), context)


def test_a_misheard_object_word_is_the_weakest_against_the_phone_loop(verifying):
    # festival-ked says "... left of duck ...": the grammar decode hears "book" at confidence 0.91-0.92 (one of
    # the regression set's two wrong moves; the last digit moves with what the process decoded before)
    heard = _heard_in_its_bench_scene(verifying, "festival-ked_pos_005.wav")
    assert "left of book" in heard.transcript and heard.confidence >= 0.9
    checks = {c.words: c.margin for c in heard.object_checks}
    assert set(checks) == {"bottle", "book"}
    assert checks["book"] < -2.0 < checks["bottle"]  # the misheard word explains its frames far worse
    # past a confidence bound it clears, the object-word check is what refuses it, naming the word
    reason = rejection_reason(heard.confidence, heard.inner_pause_seconds, None, heard.transcript,
                              Thresholds(min_confidence=0.9, min_speech_margin=-math.inf, min_object_margin=-2.0),
                              heard.speech_margin,
                              heard.object_checks)
    assert reason is not None and "'book' fits its audio worse than free phones do" in reason


def test_a_clear_instruction_verifies_close_to_the_phone_loop(verifying):
    heard = _heard_in_its_bench_scene(verifying, "festival-slt_pos_000.wav")
    assert heard.transcript == "can you place the cup inside the rubber duck for me please" and heard.accepted
    assert -0.7 < heard.speech_margin < 0.5
    assert [c.words for c in heard.object_checks] == ["cup", "rubber duck"]  # not the "can" of "can you"
    assert all(-1.0 < c.margin < 1.0 for c in heard.object_checks)


def test_the_phone_loop_is_decoded_only_for_what_would_be_accepted():
    # an off-topic negative the shipped confidence check refuses (0.49; 0.78 after some other decodes in the same
    # process): no flat phone-loop decode for it
    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer

    shipped = PocketSphinxRecognizer(load_vocabulary(), PocketSphinxConfig(min_speech_margin=-1e9, min_object_margin=-1e9))
    heard = _heard_in_its_bench_scene(shipped, "espeak_neg_000.wav")
    assert not heard.accepted and "low confidence" in heard.rejection
    assert heard.speech_margin is None and heard.object_checks == ()


def test_verification_thresholds_refuse_weak_or_unmeasured_margins():
    t = Thresholds(min_confidence=0.8, min_speech_margin=-1.0, min_object_margin=-2.0)
    checks = (WordCheck("mug", -0.5), WordCheck("box", -2.5))
    assert "free phones" in rejection_reason(0.9, 0.0, None, "put mug in box", t, -1.5, ())
    assert "not measured" in rejection_reason(0.9, 0.0, None, "put mug in box", t, None, ())
    assert "'box' fits its audio worse" in rejection_reason(0.9, 0.0, None, "put mug in box", t, -0.5, checks)
    assert rejection_reason(0.9, 0.0, None, "x", t, -0.5, (WordCheck("mug", -0.5),)) is None
    off = Thresholds(0.8, min_speech_margin=-math.inf)
    assert rejection_reason(0.9, 0.0, None, "x", off, None, ()) is None  # off: not looked at
    assert not off.verifies and t.verifies and Thresholds().verifies  # the speech margin is on as shipped


def _outcome(expected: tuple[str, str, str] | None, transcript: str, confidence: float, speech: float) -> Outcome:
    instruction = None if expected is None else Instruction(expected[0], expected[1], Relation.parse(expected[2]), "")
    recognition = Recognition(transcript, confidence, "pocketsphinx", 0.1, 2.0, inner_pause_seconds=0.0,
                              speech_margin=speech)
    recording = Recording(Path("a.wav"), "", instruction, None, None, None, None, "a")
    return Outcome(recording, Heard(recognition, None, None, 0.1), None, 2.0)


def test_calibration_with_the_speech_margin_refuses_a_confident_near_miss():
    parser = Parser(load_vocabulary())
    outcomes = [
        _outcome(("mug", "box", "inside"), "put the mug in the box", 0.90, -0.4),
        _outcome(("cube", "tray", "on_top"), "put the cube on the tray", 0.93, -0.6),
        _outcome(None, "move the tray behind the teddy bear", 0.95, -1.8),  # "move the chair behind the table"
    ]
    without = calibrate(outcomes, parser, margins=(0.0,))
    assert without.min_confidence > 0.95 and figures(outcomes, without, parser)["accepted_right"] == 0
    verified = calibrate(outcomes, parser, margins=(0.0,), speech_margins=SPEECH_MARGINS)
    f = figures(outcomes, verified, parser)
    assert f["accepted_right"] == 2 and f["negatives_refused"] == 1
    assert -1.8 < verified.min_speech_margin <= -0.6 and verified.min_object_margin == -math.inf
    assert not decide(outcomes[2], verified, parser).accepted


def test_verify_without_hold_out_is_refused(capsys):
    code = main(["bench", "asr", "--recordings", str(REGRESSION), "--verify", "speech"])
    err = capsys.readouterr().err
    assert code == 2 and "--hold-out" in err and "Traceback" not in err


@pytest.mark.slow
def test_bench_hold_out_calibrates_the_verification_margins(regression_sample, capsys):
    import json

    code = main(["bench", "asr", "--recordings", str(regression_sample), "--hold-out", "festival-slt", "--scene-objects", "4",
                 "--engine", "pocketsphinx", "--verify", "speech", "objects", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["verify"] == ["objects", "speech"] and summary["runner_up_margins"] == [0.0]
    thresholds = summary["results"][0]["thresholds"]
    assert {"min_speech_margin", "min_object_margin"} <= set(thresholds)
    measured = [d for d in summary["decodes"] if d["speech_margin"] is not None]
    assert measured and all(d["confidence"] >= 0.7 for d in measured)  # only what the lowest threshold accepts
    assert all(c["words"] and c["margin"] < 5 for d in measured for c in d["object_checks"])
