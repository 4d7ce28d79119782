"""The real recognizers over recordings/: accuracy and rejection pinned at what they measurably achieve.

Thresholds are the measured values (docs/speech.md, "Speech accuracy") minus a small margin; they guard
against regressions, not against the engine's limits. If the grammar or decoder improves,
raise them.
"""

from __future__ import annotations

import os

import pytest

from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.speech.audio import read_wav
from assistant.speech.engines import VOSK_MODEL_ENV, make_recognizer
from assistant.speech.evaluation import evaluate
from assistant.speech.manifest import default_recordings_dir, load_manifest
from assistant.speech.pocketsphinx_engine import PocketSphinxRecognizer
from assistant.speech.understanding import understand

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def vocabulary():
    return load_vocabulary()


@pytest.fixture(scope="module")
def pocketsphinx_evaluation(vocabulary):
    return evaluate(load_manifest(), PocketSphinxRecognizer(vocabulary), Parser(vocabulary))


def test_manifest_covers_the_grammar(vocabulary):
    """Every verb, object phrase and relation phrase is spoken in at least one recording."""
    texts = " | ".join(f" {r.text} " for r in load_manifest())
    for phrase in vocabulary.verbs + vocabulary.object_phrases() + vocabulary.relation_phrases():
        assert f" {phrase} " in texts, phrase
    assert len(load_manifest()) >= 150


def test_one_clean_recording_exactly(vocabulary):
    """A US-English recording decodes to its exact words and slots, confidently enough to be acted on."""
    recording = next(r for r in load_manifest() if r.path.name == "pos_001.wav")
    heard = understand(read_wav(recording.path), PocketSphinxRecognizer(vocabulary), Parser(vocabulary))
    assert heard.recognition.transcript == recording.text
    assert heard.instruction == recording.expected.__class__(
        recording.expected.subject, recording.expected.reference, recording.expected.relation,
        recording.text)


def test_pocketsphinx_accuracy(pocketsphinx_evaluation):
    summary = pocketsphinx_evaluation.summary()
    print("\nPocketSphinx over recordings/:", summary)
    accuracy = pocketsphinx_evaluation.slot_accuracy()
    # measured: relation 0.887, subject 0.923, reference 0.857, full 0.786; accepted right 0.196 as shipped
    # (0.226 / wrong 0.018 with the confidence alone)
    # (the shipped refusal threshold 0.92, calibrated on three synthesizer families, trades right for wrong)
    assert accuracy["relation"] >= 0.87
    assert accuracy["subject"] >= 0.91
    assert accuracy["reference"] >= 0.84
    assert accuracy["full"] >= 0.77
    rates = pocketsphinx_evaluation.accepted_rates()
    assert rates["accepted_correct"] >= 0.18  # 0.196 as shipped: the speech margin asks back some the confidence took
    assert rates["accepted_wrong"] <= 0.03


def test_pocketsphinx_rejects_the_original_negatives(pocketsphinx_evaluation):
    """Silence, noise and the original off-topic speech (neg_168..181) are refused, but for one held-out
    file: "tell me a joke" (neg_169, odd: not used to set the threshold) decodes as "set ring on duck"
    at confidence 0.81, just above the 0.80 that rejects every even-indexed negative."""
    accepted = [o.recording.path.name for o in pocketsphinx_evaluation.outcomes
                if o.recording.expected is None and o.heard.ok
                and int(o.recording.path.stem.split("_")[1]) < 182]
    assert accepted in ([], ["neg_169.wav"])


def test_pocketsphinx_held_out_negative_rejection(pocketsphinx_evaluation):
    """Near-miss negatives (neg_182..205) included: min_confidence 0.80 rejects every
    even-indexed negative (the calibration half, max confidence 0.7956); the odd-indexed half is
    held out. Measured: held-out 17/19 (0.895; "tell me a joke" passes as "set ring on duck" and
    "put the spoon on the plate" as "put can onto a plate"), all 36/38 (0.947)."""
    outcomes = pocketsphinx_evaluation.outcomes
    negatives = [(i, o) for i, o in enumerate(outcomes) if o.recording.expected is None]
    assert len(negatives) >= 38
    calibration = [o for i, o in negatives if i % 2 == 0]
    held_out = [o for i, o in negatives if i % 2 == 1]
    assert not any(o.heard.ok for o in calibration)
    assert sum(not o.heard.ok for o in held_out) / len(held_out) >= 0.85
    assert pocketsphinx_evaluation.accepted_rates()["negatives_rejected"] >= 0.92


def test_pocketsphinx_reports_consistent_timing(pocketsphinx_evaluation):
    """Speed is a benchmark, not a timed test (`assistant bench asr`: median RTF 0.080 on 2 idle
    cores; a bound here failed when other jobs shared the cores). What a test can hold: every
    decoded file was timed, and the summary's figures are ordered as they must be."""
    timing = pocketsphinx_evaluation.timing()
    decoded = [o.heard for o in pocketsphinx_evaluation.outcomes if o.heard.recognition is not None]
    assert decoded and all(h.recognition.seconds > 0 and h.recognition.audio_seconds > 0 for h in decoded)
    assert 0 < timing["median_rtf"] and 0 < timing["median_latency_s"] <= timing["max_latency_s"]


def test_stress_subset_is_separate_and_pinned(vocabulary):
    """Regional voices (recordings/stress/, not in the main manifest): reported on their own.

    Measured full accuracy 0.444 (8/18), none accepted; this pins the decode, not a target.
    """
    stress = load_manifest(default_recordings_dir() / "stress")
    assert len(stress) == 18 and {r.voice for r in stress} == {"en-gb-x-gbclan", "en-029", "en-gb-scotland"}
    assert not {r.path.name for r in stress} & {r.path.name for r in load_manifest()}
    evaluation = evaluate(stress, PocketSphinxRecognizer(vocabulary), Parser(vocabulary))
    print("\nPocketSphinx over recordings/stress/:", evaluation.summary())
    assert evaluation.slot_accuracy()["full"] >= 0.38


@pytest.mark.skipif(not os.environ.get(VOSK_MODEL_ENV),
                    reason=f"no Vosk model: set {VOSK_MODEL_ENV} to an English model directory")
def test_vosk_accuracy(vocabulary):
    recognizer = make_recognizer("vosk", vocabulary)
    evaluation = evaluate(load_manifest(), recognizer, Parser(vocabulary))
    print("\nVosk over recordings/:", evaluation.summary())
    assert evaluation.slot_accuracy()["full"] >= 0.90
    assert evaluation.accepted_rates()["negatives_rejected"] == 1.0


@pytest.fixture(scope="module")
def pocketsphinx_scene_evaluation(vocabulary):
    return evaluate(load_manifest(), PocketSphinxRecognizer(vocabulary), Parser(vocabulary), table_size=4)


def test_pocketsphinx_in_a_scene(pocketsphinx_scene_evaluation, pocketsphinx_evaluation):
    """Heard in a scene (the subject held, the reference among 4 objects on the table: what `run --wav`
    and study replays listen for), far fewer object words are confused and negatives are still refused."""
    scene, open_grammar = pocketsphinx_scene_evaluation, pocketsphinx_evaluation
    print("\nPocketSphinx in a 4-object scene:", scene.summary())
    assert scene.slot_accuracy()["full"] >= open_grammar.slot_accuracy()["full"] + 0.05
    assert scene.slot_accuracy()["full"] >= 0.87
    rates = scene.accepted_rates()
    # measured 0.452 / 0 / 38 of 38 under the shipped thresholds (confidence 0.92, inner pause 0.5 s)
    assert rates["accepted_correct"] >= 0.43
    assert rates["accepted_wrong"] <= 0.01
    assert rates["negatives_rejected"] >= 0.97


def test_the_same_file_decodes_the_same_whatever_came_before(vocabulary):
    """The front end is re-initialised per utterance: decoding other files in between (or in a scene)
    does not change a file's transcript or confidence."""
    from assistant.language.context import SceneContext

    recognizer = PocketSphinxRecognizer(vocabulary)
    recordings = {r.path.name: r for r in load_manifest()}
    audio, other = read_wav(recordings["pos_004.wav"].path), read_wav(recordings["pos_022.wav"].path)
    first = recognizer.recognize(audio)
    recognizer.recognize(other)
    recognizer.recognize(audio, SceneContext.restricted(["teddy bear"], ["ball", "box"]))
    again = recognizer.recognize(audio)
    assert (again.transcript, again.confidence) == (first.transcript, first.confidence)
