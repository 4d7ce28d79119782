"""WAV reading to 16 kHz mono, clear errors for bad files, energy VAD and endpointing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import wavfile

from assistant.speech.audio import SAMPLE_RATE, read_wav
from assistant.speech.errors import AudioInputError
from assistant.speech.vad import Endpointer, contains_speech


def tone(rate: int, seconds: float, amplitude: float = 0.5) -> np.ndarray:
    t = np.arange(int(rate * seconds)) / rate
    return amplitude * np.sin(2 * np.pi * 440 * t)


@pytest.mark.parametrize("rate", [8000, 16000, 22050, 44100, 48000])
@pytest.mark.parametrize("kind", ["int16", "float32", "uint8", "int32"])
def test_any_rate_and_format_becomes_16k_int16(tmp_path, rate, kind):
    x = tone(rate, 1.0)
    data = {
        "int16": (x * 32767).astype(np.int16),
        "float32": x.astype(np.float32),
        "uint8": (x * 127 + 128).astype(np.uint8),
        "int32": (x * 2**31 * 0.99).astype(np.int32),
    }[kind]
    path = tmp_path / "a.wav"
    wavfile.write(path, rate, data)
    audio = read_wav(path)
    assert audio.sample_rate == SAMPLE_RATE and audio.samples.dtype == np.int16
    assert abs(len(audio.samples) - SAMPLE_RATE) <= 1
    rms = np.sqrt(np.mean((audio.samples / 32768.0) ** 2))
    assert rms == pytest.approx(0.5 / np.sqrt(2), rel=0.05)


def test_stereo_is_mixed_down(tmp_path):
    x = (tone(44100, 0.5) * 32767).astype(np.int16)
    path = tmp_path / "s.wav"
    wavfile.write(path, 44100, np.stack([x, x], axis=1))
    assert read_wav(path).samples.ndim == 1


@pytest.mark.parametrize("content, message", [(b"", "cannot read"), (b"hello world", "cannot read")])
def test_not_a_wav(tmp_path, content, message):
    path = tmp_path / "bad.wav"
    path.write_bytes(content)
    with pytest.raises(AudioInputError, match=message):
        read_wav(path)


def test_empty_and_missing(tmp_path):
    path = tmp_path / "empty.wav"
    wavfile.write(path, 16000, np.zeros(0, dtype=np.int16))
    with pytest.raises(AudioInputError, match="no audio"):
        read_wav(path)
    with pytest.raises(AudioInputError, match="not found"):
        read_wav(tmp_path / "missing.wav")


def test_a_folder_is_not_called_missing(tmp_path):
    """`--wav DIR` says it is a folder and asks for a WAV file in it, not "audio file not found"."""
    with pytest.raises(AudioInputError, match="is a folder; give a WAV file in it"):
        read_wav(tmp_path)


def test_vad_and_endpointer(tmp_path):
    silence = np.zeros(SAMPLE_RATE, dtype=np.int16)
    speech = (tone(SAMPLE_RATE, 0.5, 0.3) * 32767).astype(np.int16)
    path = tmp_path / "x.wav"
    wavfile.write(path, SAMPLE_RATE, np.concatenate([silence, speech, silence]))
    assert contains_speech(read_wav(path))
    wavfile.write(path, SAMPLE_RATE, silence)
    assert not contains_speech(read_wav(path))
    endpointer = Endpointer()
    endpointer.push(silence)
    assert not endpointer.started
    endpointer.push(speech)
    assert endpointer.started and not endpointer.done
    endpointer.push(silence)
    assert endpointer.done
