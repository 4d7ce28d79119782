"""Audio -> Recognition -> Instruction: the one path `listen`, `bench asr` and `run` share."""

from __future__ import annotations

import time
from dataclasses import dataclass

from assistant.language.context import SceneContext
from assistant.language.errors import NotUnderstoodError
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.speech.audio import Audio
from assistant.speech.errors import AmbiguousSpeechError, NoSpeechError, RejectedSpeechError, UnsureSpeechError
from assistant.speech.recognizer import Ambiguity, Recognition, Recognizer
from assistant.speech.vad import contains_speech, speech_seconds


@dataclass(frozen=True)
class UtteranceLimits:
    """How long an instruction can be: shorter is a cough or a click, longer is not for the robot.

    The longest instruction of the voice corpus (recordings/voices/, its slowest voices included)
    is 4.4 s of speech; the bound is one and a half times that. A reading, a radio or a
    conversation goes on for longer and is refused without being decoded at all.
    """

    min_speech_seconds: float = 0.4
    max_speech_seconds: float = 6.5


ANSWER_LIMITS = UtteranceLimits(min_speech_seconds=0.2, max_speech_seconds=2.0)
"""How long the answer to a yes/no question can be: one word, so shorter than any instruction (espeak-ng
says "yes" in 0.27-0.57 s and "no" in 0.21-0.60 s at 250-120 words per minute; under the instruction's 0.4 s
a quick "yes" was refused undecoded) and no longer than "yes please" said slowly."""


@dataclass(frozen=True)
class Unsure:
    """A decode in the confirm band that parses to an instruction: to be asked back, not acted on.

    transcript: the words heard; instruction: what they parse to; confidence: the engine's (below the
    acting threshold, at or above the confirm band's floor).
    """

    transcript: str
    instruction: Instruction
    confidence: float

    def question(self) -> str:
        return f"Did you say: {self.transcript}? Please say yes or no."


@dataclass(frozen=True)
class Heard:
    """What the assistant made of one utterance.

    Exactly one of `instruction` and `error` is set; `error` is the "please repeat" reason.
    `recognition` is None when no decoding happened (silence, or speech too short or too long).
    `seconds` is the time from having the whole utterance to the parsed instruction (every check,
    decode and parse): the end-of-speech latency.
    """

    recognition: Recognition | None
    instruction: Instruction | None
    error: NotUnderstoodError | None
    seconds: float

    @property
    def ok(self) -> bool:
        return self.instruction is not None

    @property
    def ambiguity(self) -> Ambiguity | None:
        """The two objects to ask about, when that is why nothing was understood."""
        return self.error.ambiguity if isinstance(self.error, AmbiguousSpeechError) else None

    @property
    def unsure(self) -> Unsure | None:
        """The instruction to ask back ("Did you say ...?"), when a confirm-band confidence is why it was not acted on."""
        return self.error.unsure if isinstance(self.error, UnsureSpeechError) else None

    def instruction_or_raise(self) -> Instruction:
        if self.error is not None:
            raise self.error
        assert self.instruction is not None
        return self.instruction


def understand(audio: Audio, recognizer: Recognizer, parser: Parser, context: SceneContext | None = None,
               limits: UtteranceLimits = UtteranceLimits()) -> Heard:
    """Recognize and parse one utterance; not-understood cases come back as `Heard.error`.

    `context`: listen only for the objects of the scene (`assistant.language.context`).
    """
    start = time.perf_counter()
    if not contains_speech(audio):
        error = NoSpeechError(f"no speech in {audio.source or 'the audio'} (silence); please repeat")
        return Heard(None, None, error, time.perf_counter() - start)
    spoken = speech_seconds(audio)
    if not limits.min_speech_seconds <= spoken <= limits.max_speech_seconds:
        error = RejectedSpeechError(
            f"did not understand: {spoken:.1f} s of speech, an instruction takes "
            f"{limits.min_speech_seconds:g}-{limits.max_speech_seconds:g} s; please repeat")
        return Heard(None, None, error, time.perf_counter() - start)
    recognition = recognizer.recognize(audio, context)
    if recognition.ambiguity is not None:
        error = AmbiguousSpeechError(
            f"did not understand: {recognition.ambiguity.describe()}; which one?", recognition.ambiguity)
        return Heard(recognition, None, error, time.perf_counter() - start)
    if not recognition.accepted and recognition.unsure:
        try:
            instruction = parser.parse(recognition.transcript)
        except NotUnderstoodError:
            pass  # unsure of words that are no instruction: refused as any low confidence
        else:
            unsure = Unsure(recognition.transcript, instruction, recognition.confidence or 0.0)
            error = UnsureSpeechError(f"not sure I heard that right: {recognition.rejection}; did you say "
                                      f"{recognition.transcript!r}?", unsure)
            return Heard(recognition, None, error, time.perf_counter() - start)
    if not recognition.accepted:
        error = RejectedSpeechError(f"did not understand: {recognition.rejection}; please repeat")
        return Heard(recognition, None, error, time.perf_counter() - start)
    try:
        instruction = parser.parse(recognition.transcript)
    except NotUnderstoodError as error:
        return Heard(recognition, None, error, time.perf_counter() - start)
    return Heard(recognition, instruction, None, time.perf_counter() - start)
