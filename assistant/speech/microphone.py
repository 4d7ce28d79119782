"""Recording one utterance from the microphone, ended by the energy endpointer or a timeout.

sounddevice is imported only here and only when called: without the PortAudio C library its
import raises OSError, which must become a message, not a traceback for every other command.
"""

from __future__ import annotations

import time

import numpy as np

from assistant.speech.audio import SAMPLE_RATE, Audio
from assistant.speech.errors import MicrophoneUnavailableError, NoSpeechError
from assistant.speech.vad import Endpointer, VadConfig


def _sounddevice(instead: str = " or use --wav FILE"):
    try:
        import sounddevice
    except OSError as error:
        raise MicrophoneUnavailableError(
            f"cannot use the microphone: {error}; install PortAudio "
            f"(Debian/Ubuntu: apt-get install libportaudio2){instead}"
        ) from None
    return sounddevice


def input_devices(instead: str = " or use --wav FILE") -> list[str]:
    """Names of the input devices PortAudio sees; `instead` ends the error (what else to do)."""
    sd = _sounddevice(instead)
    return [d["name"] for d in sd.query_devices() if d.get("max_input_channels", 0) > 0]


def check_microphone(instead: str = " or use --wav FILE") -> None:
    """MicrophoneUnavailableError unless PortAudio is installed and sees an input device (checked before a
    recognizer is loaded, so that a missing microphone is said at once)."""
    if not input_devices(instead):
        raise MicrophoneUnavailableError(
            f"no audio input device found (PortAudio sees none); plug in a microphone{instead}")


def record_utterance(
    timeout_seconds: float = 8.0,
    max_seconds: float = 12.0,
    device: int | str | None = None,
    vad: VadConfig = VadConfig(),
) -> Audio:
    """Listen until speech starts and stops again; NoSpeechError when nobody spoke in time."""
    sd = _sounddevice()
    check_microphone()
    endpointer = Endpointer(vad, SAMPLE_RATE)
    blocks: list[np.ndarray] = []
    block = int(0.1 * SAMPLE_RATE)
    started_at = time.monotonic()
    try:
        with sd.InputStream(samplerate=SAMPLE_RATE, channels=1, dtype="int16", device=device) as stream:
            while not endpointer.done:
                data, _overflowed = stream.read(block)
                blocks.append(data[:, 0].copy())
                endpointer.push(blocks[-1])
                elapsed = time.monotonic() - started_at
                if not endpointer.started and elapsed > timeout_seconds:
                    raise NoSpeechError(f"no speech heard within {timeout_seconds:g} s; please repeat")
                if elapsed > max_seconds:
                    break
    except sd.PortAudioError as error:
        raise MicrophoneUnavailableError(
            f"cannot open audio input {device if device is not None else '(default)'}: {error}; "
            f"input devices: {', '.join(devices)}"
        ) from None
    return Audio(np.concatenate(blocks), SAMPLE_RATE, "microphone")
