"""Enrolment: prompts from the grammar, takes saved at once, resumable, usable by `train asr`."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from assistant.errors import UsageError
from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.speech.audio import read_wav
from assistant.speech.enrolment import EnrolmentSettings, enrol, enrolment_prompts
from assistant.speech.errors import NoSpeechError
from assistant.speech.manifest import load_manifest

SMALL = EnrolmentSettings(sentences=6, negatives=2, seed=1)


@pytest.fixture(scope="module")
def vocabulary():
    return load_vocabulary()


@pytest.fixture(scope="module")
def takes():
    """Real speech to stand in for a microphone: a few files of recordings/."""
    return [read_wav(r.path) for r in load_manifest()[:4]]


def _recorder(takes, fail_at: int | None = None):
    calls = {"n": 0}

    def record():
        calls["n"] += 1
        if fail_at is not None and calls["n"] == fail_at:
            raise KeyboardInterrupt
        return takes[calls["n"] % len(takes)]

    return record


def test_prompts_are_grammatical_instructions_and_a_few_negatives(vocabulary):
    prompts = enrolment_prompts(vocabulary, EnrolmentSettings(sentences=40, negatives=5, seed=3))
    assert len(prompts) == 45 and prompts == enrolment_prompts(vocabulary, EnrolmentSettings(40, 5, 3))
    parser = Parser(vocabulary)
    instructions = [p for p in prompts if p.relation is not None]
    assert len(instructions) == 40
    for p in instructions:  # what the person reads is what the manifest will say they said
        parsed = parser.parse(p.text)
        assert (parsed.subject, parsed.reference, parsed.relation.value) == (p.subject, p.reference, p.relation)
    negatives = [i for i, p in enumerate(prompts) if p.relation is None]
    assert len(negatives) == 5 and negatives[0] > 0 and negatives[-1] < 44  # spread, not bunched
    with pytest.raises(UsageError):
        enrolment_prompts(vocabulary, EnrolmentSettings(sentences=0))


def test_enrolment_writes_takes_and_a_manifest_train_asr_reads(tmp_path, vocabulary, takes):
    shown = []
    result = enrol(tmp_path, vocabulary, SMALL, record=_recorder(takes),
                   show=lambda i, n, p: shown.append((i, n, p.text)))
    assert result.complete and (result.recorded_before, result.recorded_now, result.total) == (0, 8, 8)
    assert [s[0] for s in shown] == list(range(8))
    rows = load_manifest(tmp_path)
    prompts = enrolment_prompts(vocabulary, SMALL)
    assert [r.text for r in rows] == [p.text for p in prompts]
    assert sum(r.expected is None for r in rows) == 2
    for row, prompt in zip(rows, prompts):
        if prompt.relation is not None:
            assert (row.expected.subject, row.expected.reference, row.expected.relation.value) == (
                prompt.subject, prompt.reference, prompt.relation)
        audio = read_wav(row.path)
        assert audio.sample_rate == 16000 and audio.seconds > 0.5


def test_an_interrupted_enrolment_resumes_without_duplicates(tmp_path, vocabulary, takes):
    with pytest.raises(KeyboardInterrupt):
        enrol(tmp_path, vocabulary, SMALL, record=_recorder(takes, fail_at=4), show=lambda *a: None)
    assert len(load_manifest(tmp_path)) == 3
    with open(tmp_path / "manifest.jsonl", "a") as manifest:  # a kill in the middle of a write
        manifest.write('{"file": "enrol_0003.wav", "te')
    result = enrol(tmp_path, vocabulary, SMALL, record=_recorder(takes), show=lambda *a: None)
    assert (result.recorded_before, result.recorded_now) == (3, 5)
    files = [r.path.name for r in load_manifest(tmp_path)]
    assert files == [f"enrol_{i:04d}.wav" for i in range(8)]


def test_enrolment_refuses_other_settings_in_the_same_folder(tmp_path, vocabulary, takes):
    enrol(tmp_path, vocabulary, SMALL, record=_recorder(takes), show=lambda *a: None)
    with pytest.raises(UsageError, match="other settings"):
        enrol(tmp_path, vocabulary, EnrolmentSettings(6, 2, seed=2), record=_recorder(takes), show=lambda *a: None)


def test_silence_is_asked_again_then_reported(tmp_path, vocabulary, takes):
    attempts = {"n": 0}

    def shy():
        attempts["n"] += 1
        if attempts["n"] <= 2:
            raise NoSpeechError("no speech")
        return takes[0]

    result = enrol(tmp_path / "a", vocabulary, EnrolmentSettings(1, 0, 0), record=shy, show=lambda *a: None)
    assert result.recorded_now == 1 and attempts["n"] == 3

    def silent():
        raise NoSpeechError("no speech")

    with pytest.raises(NoSpeechError, match="rerun"):
        enrol(tmp_path / "b", vocabulary, EnrolmentSettings(1, 0, 0), record=silent, show=lambda *a: None)
    assert load_manifest(tmp_path / "b") == []


def test_cli_enrol_without_a_microphone_writes_nothing(tmp_path, cli):
    from assistant.speech.errors import MicrophoneUnavailableError
    from assistant.speech.microphone import input_devices

    try:
        if input_devices():
            pytest.skip("this machine has a microphone")
    except MicrophoneUnavailableError:
        pass
    done = cli("enrol", "--out", tmp_path / "me")
    assert done.returncode == 6 and "Traceback" not in done.stderr
    assert "microphone" in done.stderr and not (tmp_path / "me").exists()


@pytest.mark.slow
@pytest.mark.skipif(not (shutil.which("espeak-ng") and shutil.which("sox") and shutil.which("sphinx_fe")),
                    reason="needs espeak-ng, sox and SphinxTrain (apt-get install -y espeak-ng sox sphinxtrain "
                    "sphinxbase-utils pocketsphinx)")
def test_an_enrolled_voice_can_be_adapted_to(tmp_path, vocabulary):
    """A synthetic speaker reads the prompts; `assistant train asr` adapts on what was enrolled."""
    def speak():
        text = speak.prompt.text
        raw, wav = tmp_path / "raw.wav", tmp_path / "take.wav"
        subprocess.run(["espeak-ng", "-v", "en-us+m3", "-w", str(raw), text], check=True)
        subprocess.run(["sox", str(raw), "-r", "16000", "-c", "1", "-b", "16", str(wav)], check=True)
        return read_wav(wav)

    def show(index, total, prompt):
        speak.prompt = prompt

    settings = EnrolmentSettings(sentences=30, negatives=3, seed=0)
    enrol(tmp_path / "me", vocabulary, settings, record=speak, show=show)
    done = subprocess.run([sys.executable, "-m", "assistant", "train", "asr", "--recordings", str(tmp_path / "me"),
                           "--out", str(tmp_path / "me" / "model"), "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    card = json.loads(done.stdout)
    assert card["utterances"] == 30 and card["calibration_negatives"] == 3
