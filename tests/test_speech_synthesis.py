"""Speech synthesis by family: espeak-ng and festival's voices, shared by replays, evaluations and the corpus."""

from __future__ import annotations

import shutil

import pytest

from assistant.cli import main
from assistant.errors import UsageError
from assistant.speech.audio import read_wav
from assistant.speech.synthesis import DEFAULT_VOICE, FAMILIES, Voice, festival_variant, synthesize
from assistant.study.replay import ReplaySettings


def test_families_exclude_flite_which_is_held_out_for_acceptance():
    assert FAMILIES == ("espeak", "festival-ked", "festival-slt")


def test_unknown_family_is_refused_with_the_choices(tmp_path):
    with pytest.raises(UsageError, match="festival-slt"):
        synthesize("put the mug in the box", DEFAULT_VOICE, 155, tmp_path / "x.wav", "flite")
    assert not list(tmp_path.iterdir())


def test_festival_variant_maps_speed_and_pitch_into_the_corpus_ranges():
    assert festival_variant(DEFAULT_VOICE, DEFAULT_VOICE.speed) == (1.0, 0)
    assert festival_variant(Voice("en-us", 155, 99), 300) == (1.25, 196)
    assert festival_variant(Voice("en-us", 155, 0), 60) == (0.8, -200)


def test_replay_settings_name_the_voice_family_only_when_not_espeak():
    """Replays made before --voice existed keep the same settings record, so they resume."""
    assert "voice" not in ReplaySettings("audio").to_json()
    assert ReplaySettings("audio", voice="festival-slt").to_json()["voice"] == "festival-slt"


def test_replay_voice_without_audio_speech_is_refused(tmp_path, capsys):
    code = main(["study", "replay", str(tmp_path / "none.json"), "--out", str(tmp_path / "out"),
                 "--voice", "festival-slt"])
    assert code == 2 and "--speech audio" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(shutil.which("text2wave") is None or shutil.which("sox") is None,
                    reason="needs festival festvox-us-slt-hts sox")
def test_festival_slt_says_an_instruction_as_16khz_speech(tmp_path):
    out = synthesize("put the mug in the box", Voice("en-us", 170, 70), 170, tmp_path / "a.wav", "festival-slt")
    audio = read_wav(out)
    assert audio.sample_rate == 16000 and 0.8 < audio.seconds < 3.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.wav"]  # the raw take and text file are gone


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("text2wave") is None or shutil.which("sox") is None,
                    reason="needs festival festvox-us-slt-hts sox")
def test_audio_replay_in_a_held_out_family_says_and_hears_festival(tmp_path):
    """`study replay --speech audio --voice festival-slt`: the phrasing is said by festival's HTS voice,
    recognized with the default model, and the replay's settings record the family."""
    from functools import partial

    from assistant.language.grammar import load_vocabulary
    from assistant.speech.engines import make_recognizer
    from assistant.study.log import read_log
    from assistant.study.make import MakeSettings, make_study
    from assistant.study.replay import replay_study

    vocabulary = load_vocabulary()
    study = make_study(MakeSettings(1, 1, 7), vocabulary)
    settings = ReplaySettings(speech="audio", heatmaps="oracle", voice="festival-slt")
    result = replay_study(study, tmp_path, settings, vocabulary, progress=False,
                          recognizer_factory=partial(make_recognizer, "pocketsphinx", vocabulary))
    assert result.ran == 1
    assert '"voice": "festival-slt"' in (tmp_path / "replay.json").read_text()
    record = read_log(tmp_path / "trials.jsonl").records[0]
    tries = record.speech_tries
    assert tries and all((tmp_path / t.audio).is_file() for t in tries)
    assert tries[0].transcript  # festival's speech was decoded to words, whatever the decision
