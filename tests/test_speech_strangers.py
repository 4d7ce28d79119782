"""Speech for voices nothing was tuned on: held-out-family calibration, refusal checks, ambiguity, length, wake."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from assistant.cli import main
from assistant.language.context import SceneContext
from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.speech.audio import Audio, read_wav
from assistant.speech.errors import AmbiguousSpeechError
from assistant.speech.evaluation import Outcome
from assistant.speech.holdout import calibrate, decide, figures
from assistant.speech.manifest import Recording, load_manifest
from assistant.speech.thresholds import Thresholds, rejection_reason, repeated_phrase
from assistant.speech.recognizer import Ambiguity, Recognition
from assistant.speech.understanding import Heard
from assistant.speech.vad import speech_seconds
from assistant.language.instruction import Instruction
from assistant.relation import Relation

REGRESSION = Path(__file__).resolve().parents[1] / "recordings" / "voices_regression"


def test_regression_set_is_small_and_names_family_and_voice():
    rows = [json.loads(line) for line in (REGRESSION / "manifest.jsonl").read_text().splitlines()]
    families = {r["family"] for r in rows}
    assert families == {"espeak", "festival-ked", "festival-slt"}  # flite is held out for acceptance
    for family in families:
        mine = [r for r in rows if r["family"] == family]
        assert 8 <= len(mine) <= 36 and all(r["voice"] for r in mine)
        assert any(r["relation"] for r in mine) and any(not r["relation"] for r in mine)
    recordings = load_manifest(REGRESSION)
    assert {r.family for r in recordings} == families
    audio = read_wav(recordings[0].path)
    assert audio.sample_rate == 16000 and audio.seconds < 8


def test_rejection_reason_applies_each_threshold():
    t = Thresholds(min_confidence=0.8, max_inner_pause_seconds=1.0, min_runner_up_margin=0.2,
                   min_speech_margin=-math.inf)  # no verification: these decodes have no flat-loop margin
    close = Ambiguity("reference", "bowl", "ball", 0.05)
    assert "low confidence" in rejection_reason(0.79, 0.0, None, "put mug in box", t)
    assert "fit no instruction word" in rejection_reason(0.95, 1.5, None, "put mug in box", t)
    assert "ambiguous between bowl and ball" in rejection_reason(0.95, 0.2, close, "put mug in bowl", t)
    assert rejection_reason(0.95, 0.2, Ambiguity("reference", "bowl", "ball", 0.5), "x", t) is None
    assert rejection_reason(0.95, None, close, "x", Thresholds(0.8, 1.0, 0.0, -math.inf)) is None  # margin 0: off


def test_a_phrase_said_twice_in_a_row_is_refused_and_no_instruction_says_one():
    """A looping decoder's "behind the bowl behind the bowl" names a bowl behind a bowl, which nobody said."""
    t = Thresholds(min_confidence=0.5, min_speech_margin=-math.inf)
    looped = "put the cube behind the bowl behind the bowl"
    assert "'behind the bowl' twice in a row" in rejection_reason(0.99, 0.0, None, looped, t)
    assert rejection_reason(0.99, 0.0, None, looped, replace(t, refuse_repeated_phrases=False)) is None
    assert rejection_reason(0.99, 0.0, None, "put the red mug behind the bowl next to the plate", t) is None
    said = [r.text for r in load_manifest(None) + load_manifest(REGRESSION) if r.expected is not None]
    assert len(said) > 150 and not [text for text in said if repeated_phrase(text.split())]


def _outcome(family: str, expected: tuple[str, str, str] | None, transcript: str, confidence: float,
             pause: float = 0.0, runner_up: Ambiguity | None = None) -> Outcome:
    instruction = None if expected is None else Instruction(expected[0], expected[1], Relation.parse(expected[2]), "")
    recognition = Recognition(transcript, confidence, "pocketsphinx", 0.1, 2.0, None, None, runner_up, pause)
    recording = Recording(Path(f"{family}.wav"), "", instruction, None, None, None, None, family)
    return Outcome(recording, Heard(recognition, None, None, 0.1), None, 2.0)


def test_calibration_refuses_every_calibration_negative_and_keeps_wrong_moves_rare():
    parser = Parser(load_vocabulary())
    outcomes = [
        _outcome("a", ("mug", "box", "inside"), "put the mug in the box", 0.95),
        _outcome("a", ("mug", "box", "inside"), "put the mug in the box", 0.85),
        _outcome("a", ("ball", "box", "inside"), "put the bowl in the box", 0.9,
                 runner_up=Ambiguity("subject", "bowl", "ball", 0.1)),
        _outcome("a", None, "put the can on the plate", 0.88),  # a near miss heard as an instruction
        _outcome("a", None, "place the cube on the tray", 0.97, pause=3.0),  # a reading: long inner pause
    ]
    t = calibrate(outcomes, parser)
    f = figures(outcomes, t, parser)
    assert f["negatives_refused"] == 2 and f["accepted_wrong"] == 0
    assert 0.89 <= t.min_confidence <= 0.95  # only confidence refuses the 0.88 near miss; 0.95 stays right
    assert t.max_inner_pause_seconds < 3.0  # the 0.97 reading is refused by its pause
    assert f["accepted_right"] == 1 and f["refused"] == 2
    # decide() re-applies the thresholds the way the recognizer does
    assert decide(outcomes[0], t, parser).right
    assert not decide(outcomes[4], Thresholds(0.6, 1.0, 0.0, -math.inf), parser).accepted
    assert decide(outcomes[4], Thresholds(0.6, math.inf, 0.0, -math.inf), parser).accepted


def test_speech_seconds_spans_first_to_last_loud_frame():
    quiet = np.zeros(16000, dtype=np.int16)
    loud = (np.sin(np.arange(8000) * 0.3) * 8000).astype(np.int16)
    audio = Audio(np.concatenate([quiet, loud, quiet, loud, quiet]))
    assert speech_seconds(audio) == pytest.approx(2.0, abs=0.04)  # 0.5 s, 1 s pause, 0.5 s
    assert speech_seconds(Audio(quiet)) == 0.0


def test_heard_carries_the_ambiguity_for_a_question():
    ambiguity = Ambiguity("reference", "bowl", "ball", 0.02)
    heard = Heard(None, None, AmbiguousSpeechError("which one?", ambiguity), 0.1)
    assert heard.ambiguity == ambiguity and not heard.ok
    assert ambiguity.describe().startswith("ambiguous between bowl and ball")


def test_hold_out_of_an_unknown_family_names_the_families(capsys):
    code = main(["bench", "asr", "--recordings", str(REGRESSION), "--hold-out", "flite"])
    err = capsys.readouterr().err
    assert code == 2 and "espeak, festival-ked, festival-slt" in err and "Traceback" not in err


@pytest.fixture(scope="module")
def recognizer():
    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer

    return PocketSphinxRecognizer(load_vocabulary(), PocketSphinxConfig(min_runner_up_margin=1e9))


@pytest.mark.slow
def test_close_runner_up_in_the_scene_asks_which_object(recognizer):
    from assistant.speech.understanding import understand

    recording = next(r for r in load_manifest(REGRESSION) if r.expected is not None)
    e = recording.expected
    table = sorted({e.reference, "plate", "cube", "book"} - {e.subject})
    heard = understand(read_wav(recording.path), recognizer, Parser(load_vocabulary()),
                       SceneContext.restricted([e.subject], table))
    assert heard.recognition is not None
    if heard.recognition.confidence >= recognizer.config.min_confidence:
        assert heard.ambiguity is not None  # every margin is below 1e9: always ask
        assert heard.ambiguity.slot == "reference" and {heard.ambiguity.heard, heard.ambiguity.alternative} <= set(table)
        assert "which one" in str(heard.error)


@pytest.mark.slow
def test_long_speech_is_refused_before_decoding(recognizer):
    from assistant.speech.understanding import understand

    pieces = [read_wav(r.path).samples for r in load_manifest(REGRESSION)[:6]]
    passage = Audio(np.concatenate(pieces), source="six instructions in a row")
    heard = understand(passage, recognizer, Parser(load_vocabulary()))
    assert heard.recognition is None and "s of speech" in str(heard.error)


@pytest.mark.slow
def test_wake_phrase_makes_the_address_obligatory():
    from assistant.language.errors import GrammarError
    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer

    vocabulary = load_vocabulary()
    woken = PocketSphinxRecognizer(vocabulary, PocketSphinxConfig(wake="robot"))
    assert "public <instruction> = robot " in woken._jsgf(None)
    with pytest.raises(GrammarError, match="wake phrase 'computer'"):
        PocketSphinxRecognizer(vocabulary, PocketSphinxConfig(wake="computer"))


@pytest.mark.slow
def test_bench_hold_out_calibrates_without_the_held_out_family(regression_sample, capsys):
    code = main(["bench", "asr", "--recordings", str(regression_sample), "--hold-out", "festival-slt", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    result = summary["results"][0]
    assert result["held_out"] == "festival-slt" and result["calibrated_on"] == ["espeak", "festival-ked"]
    held = result["held_out_figures"]
    assert held["positives"] == 2 and held["negatives"] == 1
    assert held["accepted_right"] + held["accepted_wrong"] + held["refused"] == 2
    assert len(summary["decodes"]) == 9 and held["median_rtf"] > 0


def test_calibration_with_the_runner_up_check_off_never_uses_it():
    parser = Parser(load_vocabulary())
    close = Ambiguity("subject", "bowl", "ball", 0.02)
    outcomes = [
        _outcome("a", ("ball", "box", "inside"), "put the bowl in the box", 0.99, runner_up=close),  # wrong, close
        _outcome("a", ("mug", "box", "inside"), "put the mug in the box", 0.99),
        _outcome("a", None, "put the can on the plate", 0.85),
    ]
    t = calibrate(outcomes, parser)
    assert 0.02 < t.min_runner_up_margin  # no confidence of the grid refuses the close wrong reading; the check does
    assert decide(outcomes[0], t, parser).ambiguous and decide(outcomes[1], t, parser).right
    off = calibrate(outcomes, parser, margins=(0.0,))
    assert off.min_runner_up_margin == 0.0 and decide(outcomes[0], off, parser).accepted  # the wrong move is made


def test_the_runner_up_question_does_not_buy_a_lower_confidence():
    """The question catches one object misheard as another; what it cannot see (a near miss forced onto the held
    object, a remark) only the confidence refuses, so the confidence is calibrated as if there were no question."""
    parser = Parser(load_vocabulary())
    outcomes = [
        _outcome("a", ("ball", "box", "inside"), "put the bowl in the box", 0.9,
                 runner_up=Ambiguity("subject", "bowl", "ball", 0.02)),  # wrong, and only the question sees it
        *[_outcome("a", ("mug", "box", "inside"), "put the mug in the box", 0.85) for _ in range(3)],
        _outcome("a", ("mug", "box", "inside"), "put the mug in the box", 0.95),
        _outcome("a", None, "put the can on the plate", 0.8),
    ]
    t = calibrate(outcomes, parser)
    assert t.min_confidence > 0.9 and t.min_runner_up_margin > 0.02
    assert not decide(outcomes[1], t, parser).accepted and decide(outcomes[4], t, parser).right


def test_no_runner_up_without_hold_out_is_refused(capsys):
    code = main(["bench", "asr", "--recordings", str(REGRESSION), "--no-runner-up"])
    assert code == 2 and "--hold-out" in capsys.readouterr().err


def test_a_voice_adaptation_set_says_none_of_the_scored_sentences(monkeypatch):
    """`make_voice_corpus.py --adaptation`: each family its own draw of other sentences than any scored set's."""
    import sys

    repo = Path(__file__).resolve().parents[1]
    monkeypatch.syspath_prepend(str(repo / "scripts"))
    corpus = __import__("make_voice_corpus")
    scored = corpus.scored_sentences(repo / "recordings")
    assert len(scored) > 200  # recordings/ and the committed voices_regression/
    drawn = {family: [item["text"] for item in corpus.sentences("adaptation", family, repo / "recordings")]
             for family in corpus.FAMILIES}
    for texts in drawn.values():
        assert len(texts) == corpus.POSITIVES["adaptation"] and not scored & set(texts)
    assert drawn["espeak"] != drawn["festival-slt"]
    sys.modules.pop("make_voice_corpus", None)
