"""The interface every recognizer engine implements, and the typed result it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from assistant.language.context import SceneContext
from assistant.speech.audio import Audio


@dataclass(frozen=True)
class Recognition:
    """One decoded utterance.

    transcript: words the engine heard ("" when nothing); confidence: engine-specific in [0, 1];
    rejection: why the engine will not vouch for the transcript (None when accepted);
    seconds: decoding wall time; audio_seconds: length of the audio decoded.
    """

    transcript: str
    confidence: float | None
    engine: str
    seconds: float
    audio_seconds: float
    rejection: str | None = None

    @property
    def accepted(self) -> bool:
        return self.rejection is None

    @property
    def real_time_factor(self) -> float:
        return self.seconds / self.audio_seconds if self.audio_seconds > 0 else float("inf")


class Recognizer(Protocol):
    """Turns one utterance of audio into a Recognition; restricted to the grammar's phrases.

    A `context` narrows the objects it listens for to those of the scene (None: every object).
    """

    name: str

    def recognize(self, audio: Audio, context: SceneContext | None = None) -> Recognition: ...
