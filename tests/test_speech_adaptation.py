"""Acoustic-model adaptation: the Sphinx file formats, the checks before SphinxTrain runs, and
(slow) the whole adaptation on the generated adaptation set, scored over recordings/.

The slow test needs espeak-ng and sox (to synthesize the adaptation set) and SphinxTrain
(`apt-get install -y sphinxtrain sphinxbase-utils pocketsphinx`); `.ci/run` installs them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from assistant.language.grammar import load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.relation import Relation
from assistant.speech.adaptation import (
    CARD,
    MODEL_FILES,
    AcousticModelError,
    AdaptationError,
    AdaptationToolsMissingError,
    AdaptedModel,
    adapt_acoustic_model,
    check_transcripts,
    feature_params,
    find_tools,
)
from assistant.speech.engines import describe_recognizer, make_recognizer
from assistant.speech.evaluation import evaluate
from assistant.speech.manifest import Recording, default_recordings_dir, load_manifest
from assistant.speech.pocketsphinx_engine import model_dir
from assistant.speech.sphinx_files import AcousticModelFileError, read_s3_array, read_sendump, write_s3_array

REPO = Path(__file__).resolve().parents[1]
BASE = model_dir() / "en-us" / "en-us"
DICTIONARY = model_dir() / "en-us" / "cmudict-en-us.dict"


def test_sendump_decodes_to_mixture_weights():
    """The wheel's 8-bit sendump: one weight per (senone, stream, codeword), each row close to a distribution."""
    weights = read_sendump(BASE / "sendump")
    assert weights.shape == (5126, 3, 128)
    sums = weights.sum(axis=2)
    assert 0.85 < sums.min() and sums.max() <= 1.0 + 1e-9  # quantisation loses a little mass, never adds
    assert weights.min() > 0


def test_s3_array_round_trip_and_alignment(tmp_path):
    array = np.random.default_rng(0).random((7, 3, 5))
    path = tmp_path / "mixture_weights"
    write_s3_array(path, array)
    raw = path.read_bytes()
    assert raw.startswith(b"s3\n") and b"chksum0" not in raw  # SphinxTrain wants a checksum if the key exists
    assert (raw.index(b"endhdr\n") + len(b"endhdr\n")) % 4 == 0
    np.testing.assert_allclose(read_s3_array(path), array, rtol=1e-6)
    with pytest.raises(ValueError):
        write_s3_array(path, array[0])


def test_malformed_model_files_are_named(tmp_path):
    (tmp_path / "sendump").write_bytes(b"\x05\x00")
    with pytest.raises(AcousticModelFileError, match="truncated"):
        read_sendump(tmp_path / "sendump")
    (tmp_path / "means").write_bytes(b"not sphinx")
    with pytest.raises(AcousticModelFileError, match="not a Sphinx-III"):
        read_s3_array(tmp_path / "means")


def test_feature_params_are_read_from_the_model():
    params = feature_params(BASE / "feat.params")
    assert params["-feat"] == "1s_c_d_dd" and params["-svspec"] == "0-12/13-25/26-38"


def test_missing_tools_are_named_with_their_packages(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(AdaptationToolsMissingError) as error:
        find_tools(search=[str(tmp_path)])
    message = str(error.value)
    assert "bw (sphinxtrain)" in message and "sphinx_fe (sphinxbase-utils)" in message
    assert "apt-get install -y sphinxtrain sphinxbase-utils pocketsphinx" in message
    assert error.value.exit_code == 6


def _recording(tmp_path: Path, text: str, relation: str | None = "left") -> Recording:
    expected = None if relation is None else Instruction("mug", "box", Relation.parse(relation), text)
    return Recording(tmp_path / "x.wav", text, expected, None, None, None)


def test_transcript_words_need_pronunciations(tmp_path):
    check_transcripts([_recording(tmp_path, "put the mug left of the box")], DICTIONARY)
    with pytest.raises(AdaptationError, match="zxqv"):
        check_transcripts([_recording(tmp_path, "put the zxqv left of the box")], DICTIONARY)


def test_adaptation_refuses_bad_input_before_running_anything(tmp_path):
    vocabulary = load_vocabulary()
    no_tools = {"sphinx_fe": Path("/nonexistent")}  # never reached: the checks come first
    few = [_recording(tmp_path, "put the mug left of the box")] * 5
    with pytest.raises(AdaptationError, match="at least 20"):
        adapt_acoustic_model(few, tmp_path / "model", vocabulary, tools=no_tools)
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "notes.txt").write_text("keep me")
    with pytest.raises(AdaptationError, match="not an adapted acoustic model"):
        adapt_acoustic_model(few * 5, tmp_path / "precious", vocabulary, tools=no_tools)
    assert (tmp_path / "precious" / "notes.txt").read_text() == "keep me"


def test_adapted_model_directory_is_checked(tmp_path):
    with pytest.raises(AcousticModelError, match="not found.*assistant train asr"):
        AdaptedModel.load(tmp_path / "nothing")
    (tmp_path / "partial").mkdir()
    with pytest.raises(AcousticModelError, match="missing mdef"):
        AdaptedModel.load(tmp_path / "partial")
    model = tmp_path / "model"
    model.mkdir()
    for name in MODEL_FILES:
        (model / name).write_bytes(b"")
    (model / CARD).write_text(json.dumps({"version": 99}))
    with pytest.raises(AcousticModelError, match="version 99"):
        AdaptedModel.load(model)
    with pytest.raises(AcousticModelError):
        make_recognizer("pocketsphinx", load_vocabulary(), acoustic_model=tmp_path / "partial")


def test_acoustic_model_option_is_refused_for_vosk(tmp_path):
    from assistant.speech.errors import EngineUnavailableError

    with pytest.raises(EngineUnavailableError, match="PocketSphinx model"):
        make_recognizer("vosk", load_vocabulary(), vosk_model=tmp_path, acoustic_model=tmp_path)


def test_cli_train_asr_without_a_manifest_says_how_to_make_one(tmp_path, cli):
    done = cli("train", "asr", "--recordings", tmp_path, "--out", tmp_path / "model")
    assert done.returncode != 0 and "Traceback" not in done.stderr
    assert "manifest" in done.stderr


def test_cli_train_asr_names_the_families_a_manifest_has(tmp_path, cli):
    rows = [{"file": f"{family}.wav", "text": "put the mug in the box", "subject": "mug", "reference": "box",
             "relation": "inside", "family": family} for family in ("espeak", "festival-ked")]
    (tmp_path / "manifest.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    done = cli("train", "asr", "--recordings", tmp_path, "--out", tmp_path / "model", "--families", "festival-slt")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "festival-slt not in" in done.stderr and "espeak, festival-ked" in done.stderr
    assert not (tmp_path / "model").exists()


# --- the whole adaptation (slow) ------------------------------------------------------------------

TOOLS_PRESENT = all(shutil.which(t) for t in ("espeak-ng", "sox", "sphinx_fe", "pocketsphinx_mdef_convert"))
try:
    find_tools()
except AdaptationToolsMissingError:
    TOOLS_PRESENT = False


@pytest.fixture(scope="module")
def adapted(tmp_path_factory):
    if not TOOLS_PRESENT:
        pytest.skip("needs espeak-ng, sox and SphinxTrain: apt-get install -y espeak-ng sox sphinxtrain "
                    "sphinxbase-utils pocketsphinx")
    root = tmp_path_factory.mktemp("adaptation")
    subprocess.run([sys.executable, str(REPO / "scripts" / "make_recordings.py"), "--adaptation",
                    "--out", str(root / "set")], check=True, capture_output=True)
    done = subprocess.run([sys.executable, "-m", "assistant", "train", "asr", "--recordings", str(root / "set"),
                           "--out", str(root / "model"), "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return root, json.loads(done.stdout)


@pytest.mark.slow
def test_adaptation_set_is_disjoint_from_the_scored_recordings(adapted):
    root, _ = adapted
    adaptation = load_manifest(root / "set")
    scored = load_manifest() + load_manifest(default_recordings_dir() / "stress")
    assert len([r for r in adaptation if r.expected]) >= 1000
    assert not {r.text for r in adaptation if r.text} & {r.text for r in scored}


@pytest.mark.slow
def test_adapted_model_card(adapted):
    root, card = adapted
    model = AdaptedModel.load(root / "model")
    assert card["utterances"] == model.utterances >= 1000 and card["method"] == "map"
    assert card["calibration_negatives"] == 28
    assert 0.80 <= model.min_confidence <= 0.99 and model.warp == 0.92
    recognizer = make_recognizer("pocketsphinx", load_vocabulary(), acoustic_model=root / "model")
    assert "adapted acoustic model" in describe_recognizer(recognizer)
    assert recognizer.config.min_confidence == model.min_confidence


@pytest.mark.slow
def test_adapted_pocketsphinx_accuracy_over_recordings(adapted):
    """Adapted to the recordings' voices (on other sentences), the recognizer gets at least 97 % of the
    instructions fully right and accepts at most 2 % wrongly; silence, noise and off-topic speech are
    all refused (near misses with an unknown object may pass); the voices it was not adapted on reach
    75 %. The measured figures are in docs/speech.md.
    """
    root, _ = adapted
    vocabulary = load_vocabulary()
    recognizer = make_recognizer("pocketsphinx", vocabulary, acoustic_model=root / "model")
    evaluation = evaluate(load_manifest(), recognizer, Parser(vocabulary))
    print("\nadapted PocketSphinx over recordings/:", evaluation.summary())
    accuracy, rates = evaluation.slot_accuracy(), evaluation.accepted_rates()
    assert accuracy["full"] >= 0.97
    assert min(accuracy["subject"], accuracy["reference"], accuracy["relation"]) >= 0.98
    assert rates["accepted_correct"] >= 0.78 and rates["accepted_wrong"] <= 0.02
    assert rates["negatives_rejected"] >= 0.84
    # The original negatives (silence, noise only, off-topic: neg_168..181) are all refused; the near
    # misses (neg_182..205) are counted apart.
    assert evaluation.negatives_rejected_by_set()["original"] == "14/14"
    stress = evaluate(load_manifest(default_recordings_dir() / "stress"), recognizer, Parser(vocabulary))
    assert stress.slot_accuracy()["full"] >= 0.75


@pytest.mark.slow
def test_adapted_pocketsphinx_in_a_scene(adapted):
    """Heard in a 4-object scene, as `run --wav` and the study replays listen. Measured: full 0.994,
    accepted & correct 0.816, none accepted wrongly, negatives rejected 35/38."""
    root, _ = adapted
    vocabulary = load_vocabulary()
    recognizer = make_recognizer("pocketsphinx", vocabulary, acoustic_model=root / "model")
    evaluation = evaluate(load_manifest(), recognizer, Parser(vocabulary), table_size=4)
    print("\nadapted PocketSphinx in a 4-object scene:", evaluation.summary())
    assert evaluation.slot_accuracy()["full"] >= 0.98
    rates = evaluation.accepted_rates()
    assert rates["accepted_correct"] >= 0.78 and rates["accepted_wrong"] <= 0.01
    assert rates["negatives_rejected"] >= 0.89


@pytest.mark.slow
def test_cli_listen_with_the_adapted_model(adapted):
    root, _ = adapted
    recording = next(r for r in load_manifest() if r.path.name == "pos_006.wav")
    done = subprocess.run([sys.executable, "-m", "assistant", "listen", "--wav", str(recording.path),
                           "--acoustic-model", str(root / "model"), "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    heard = json.loads(done.stdout)
    assert (heard["subject"], heard["reference"], heard["relation"]) == (
        recording.expected.subject, recording.expected.reference, recording.expected.relation.value)
    assert "adapted acoustic model" in done.stderr


def test_negatives_are_counted_per_manifest_set(tmp_path):
    """The summary says how many of the original negatives and of the later near misses were refused."""
    from assistant.language.errors import NotUnderstoodError
    from assistant.speech.evaluation import Evaluation, Outcome
    from assistant.speech.understanding import Heard

    def negative(subset, refused):
        recording = Recording(tmp_path / "n.wav", "tell me a joke", None, None, None, None, subset)
        instruction = None if refused else Instruction("mug", "box", Relation.parse("left"), "x")
        return Outcome(recording, Heard(None, instruction, NotUnderstoodError("no") if refused else None, 0.1), None)

    evaluation = Evaluation((negative(None, True), negative(None, True), negative("near_miss", False),
                             negative("near_miss", True)))
    assert evaluation.negatives_rejected_by_set() == {"original": "2/2", "near_miss": "1/2"}
    assert {r.subset for r in load_manifest() if r.expected is None} == {None, "near_miss"}
