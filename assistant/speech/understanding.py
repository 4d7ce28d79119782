"""Audio -> Recognition -> Instruction: the one path `listen`, `bench asr` and `run` share."""

from __future__ import annotations

import time
from dataclasses import dataclass

from assistant.language.context import SceneContext
from assistant.language.errors import NotUnderstoodError
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.speech.audio import Audio
from assistant.speech.errors import NoSpeechError, RejectedSpeechError
from assistant.speech.recognizer import Recognition, Recognizer
from assistant.speech.vad import contains_speech


@dataclass(frozen=True)
class Heard:
    """What the assistant made of one utterance.

    Exactly one of `instruction` and `error` is set; `error` is the "please repeat" reason.
    `recognition` is None when no decoding happened (silence). `seconds` is the time from having
    the whole utterance to the parsed instruction (decode + parse): the end-of-speech latency.
    """

    recognition: Recognition | None
    instruction: Instruction | None
    error: NotUnderstoodError | None
    seconds: float

    @property
    def ok(self) -> bool:
        return self.instruction is not None

    def instruction_or_raise(self) -> Instruction:
        if self.error is not None:
            raise self.error
        assert self.instruction is not None
        return self.instruction


def understand(audio: Audio, recognizer: Recognizer, parser: Parser, context: SceneContext | None = None) -> Heard:
    """Recognize and parse one utterance; not-understood cases come back as `Heard.error`.

    `context`: listen only for the objects of the scene (`assistant.language.context`).
    """
    start = time.perf_counter()
    if not contains_speech(audio):
        error = NoSpeechError(f"no speech in {audio.source or 'the audio'} (silence); please repeat")
        return Heard(None, None, error, time.perf_counter() - start)
    recognition = recognizer.recognize(audio, context)
    if not recognition.accepted:
        error = RejectedSpeechError(f"did not understand: {recognition.rejection}; please repeat")
        return Heard(recognition, None, error, time.perf_counter() - start)
    try:
        instruction = parser.parse(recognition.transcript)
    except NotUnderstoodError as error:
        return Heard(recognition, None, error, time.perf_counter() - start)
    return Heard(recognition, instruction, None, time.perf_counter() - start)
