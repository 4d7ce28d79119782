"""The interface every recognizer engine implements, and the typed result it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from assistant.language.context import SceneContext
from assistant.speech.audio import Audio


@dataclass(frozen=True)
class Ambiguity:
    """The two best readings of an utterance differ in one object word: ask, do not act.

    slot: "subject" or "reference"; heard: the canonical object of the best reading; alternative:
    the closest other object in the slot; margin: how much better the heard one scores (natural log; 0: a
    tie), by engine:
    - PocketSphinx: the best reading against the best with `heard` left out of the slot, per 10 ms frame;
    - Whisper: the heard word against the other object's first differing token, where the two part ways
      (`whisper_engine`, "Runner-up").
    Only objects the recognizer listened for compete, so in a scene both are objects of that scene.
    """

    slot: str
    heard: str
    alternative: str
    margin: float

    def describe(self) -> str:
        return f"ambiguous between {self.heard} and {self.alternative} ({self.slot}, margin {self.margin:.3f})"


@dataclass(frozen=True)
class WordCheck:
    """One object word (or phrase: "rubber duck") of a decode, checked against what else the audio could be.

    margin (natural log; near 0: the word explains its audio as well as anything else would):
    - PocketSphinx: the grammar path's acoustic log-likelihood on the word's frames minus the flat phone
      loop's on the same frames, per 10 ms frame (a misheard word may score far below 0, but on the voice
      corpus many do not: docs/speech.md, "Verification against a flat phone loop");
    - Whisper: the word's log-probability minus that of the tokens Whisper would have written freely, in nats.
    """

    words: str
    margin: float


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
    ambiguity: Ambiguity | None = None
    """Set when the runner-up reading names another object and scores almost as well (then rejected too)."""
    runner_up: Ambiguity | None = None
    """The closest reading naming another object, when it was decoded (its margin may be large)."""
    inner_pause_seconds: float | None = None
    """Silence and filler the grammar decode placed between its first and last word: an instruction is
    said in one breath, a longer stretch is speech the grammar could not explain."""
    speech_margin: float | None = None
    """The grammar path's acoustic log-likelihood over the frames of its words minus the flat phone loop's
    on the same frames, per 10 ms frame (natural log; None: not measured)."""
    object_checks: tuple[WordCheck, ...] = ()
    """Each object word of the transcript verified against the phone loop (empty: not measured)."""
    unsure: bool = False
    """Refused only because the confidence lies in the confirm band (every other check passed): not to be acted
    on, but it may be asked back ("Did you say ...?"). `accepted` stays False, so a caller that does not ask
    refuses it as before."""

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
