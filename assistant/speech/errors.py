"""Typed failures of audio input and recognition; each message says what to do next."""

from __future__ import annotations

from assistant.errors import AssistantError, UsageError
from assistant.language.errors import NotUnderstoodError


class AudioInputError(UsageError):
    """A WAV file that is missing, unreadable, empty or not a WAV (exit 2)."""


class NoSpeechError(NotUnderstoodError):
    """Nothing that sounds like speech was heard (silence, or the microphone timed out)."""


class RejectedSpeechError(NotUnderstoodError):
    """Speech was heard but does not match the grammar well enough to act on: please repeat."""


class AmbiguousSpeechError(RejectedSpeechError):
    """The two best readings differ in an object word: ask which one instead of acting.

    `ambiguity` (assistant.speech.recognizer.Ambiguity) names both objects, for a clarifying question.
    """

    def __init__(self, message: str, ambiguity) -> None:
        super().__init__(message)
        self.ambiguity = ambiguity


class UnsureSpeechError(RejectedSpeechError):
    """Heard and parsed, but with a confidence in the confirm band: ask it back instead of acting.

    `unsure` (assistant.speech.understanding.Unsure) carries the transcript and the parsed instruction, for
    "Did you say ...?". A caller that does not ask refuses it, as any RejectedSpeechError.
    """

    def __init__(self, message: str, unsure) -> None:
        super().__init__(message)
        self.unsure = unsure


class DeviceError(AssistantError):
    """A recognizer engine or audio device this machine lacks (exit 6)."""

    exit_code = 6


class MicrophoneUnavailableError(DeviceError):
    """No PortAudio library, or no input device."""


class EngineUnavailableError(DeviceError):
    """The asked-for recognizer engine cannot run here (e.g. no Vosk model directory)."""
