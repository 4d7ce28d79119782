"""Barge-in: the microphone is listened to while a step runs, and "stop" said then halts the arm.

    listener = BargeIn(AudioUtterances(MicrophoneStream()), recognizer, parser)
    session = Session(workspace, settings, provider, parser, listener.recognizer, reply,
                      halt=listener.halt_requested)
    for utterance in listener:                               # what was said, in order
        with listener.step(session.listening_context()):     # "stop" / "cancel" now halts the arm
            record = session.handle(utterance)
    listener.close()

(`assistant.session.loop.converse` runs that loop, with the session log.)

A background thread reads the audio source and endpoints it all the time (`AudioUtterances`,
the endpointing a loop without barge-in runs too), so the sound card is never left unread while the arm
moves. Between steps an utterance is handed to the loop as it comes. During a step (`step()`)
each one is decoded at once, in the listener thread, as the session would decode it (the same
recognizer, behind a lock; the step's scene context; `Parser.control`, so the control words are
the vocabulary's `[control]` words, their one source), trimmed to its loud frames and `PAD_SECONDS`
either side (`speech_only`): "stop" or "cancel" sets the halt, which
`assistant.motion.execution.execute` polls while the arm moves; the arm then holds where it is.
That "stop" is consumed by the halt (and so is a second one in the same step). A stop heard in a
step whose arm never saw it (the step moved nothing after it) is handed on as an utterance of its
own, answered "Stopped. Nothing is moving.", so that no stop goes unanswered.

The trim is the listener's own: PocketSphinx hears a short word poorly with the endpointer's
lead-in and 0.7 s of room noise around it (espeak-ng's "stop" comes out as "drop a"; measured in
docs/session.md). The utterance handed on to the session is the one endpointed, untouched.

Anything else heard during a step is queued as the next utterance, not dropped: the person
meant it (an "undo" said while the arm still carries the can is meant for when it is done), it is
answered in the order it was said once the step is over, and dropping it would leave them to
guess whether it was heard. Each step's `heard` lists what was heard during it and what became
of it (halt, next, or stop: answered on its own).

`moving` is set when the step's first motion polls the halt: a `WavPlayback` cue on it plays a
recorded "stop" while the arm moves, deterministically (tests/test_barge_in.py). `assistant session
--wav` plays its files as turns instead (each read when the loop listens again, no listener thread),
so a file never barges in.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace

from assistant.language.context import SceneContext
from assistant.language.parser import Parser
from assistant.session.sources import AudioUtterances, Utterance
from assistant.speech.audio import Audio
from assistant.speech.errors import MicrophoneUnavailableError
from assistant.speech.recognizer import Recognition, Recognizer
from assistant.speech.understanding import understand
from assistant.speech.vad import VadConfig, frame_levels

HALT = "halt"
"""What became of a "stop" heard while the arm moved: it halted it."""
NEXT = "next"
"""Anything else heard during a step: queued as the next utterance."""
STOP = "stop"
"""A "stop" heard during a step that no motion saw: answered on its own after the step."""


class SharedRecognizer:
    """One recognizer used from the loop and the listener thread, one decode at a time (a decoder is not
    thread-safe)."""

    def __init__(self, recognizer: Recognizer) -> None:
        self.inner = recognizer
        self.name = recognizer.name
        self._lock = threading.Lock()

    def recognize(self, audio: Audio, context: SceneContext | None = None) -> Recognition:
        with self._lock:
            return self.inner.recognize(audio, context)


@dataclass(frozen=True)
class HeardDuringStep:
    """One utterance heard while a step ran: its transcript, when it ended and what became of it."""

    transcript: str | None
    ended_at: float
    """`time.perf_counter()` at its end of speech (the endpointer's decision)."""
    action: str
    """HALT, NEXT or STOP."""
    decoded_at: float
    """`time.perf_counter()` once decoded (for HALT: when the halt was asked for)."""

    def to_json(self) -> dict:
        return {"heard": self.transcript, "action": self.action,
                "decode_seconds": round(self.decoded_at - self.ended_at, 3)}


PAD_SECONDS = 0.1
"""Quiet kept either side of the loud frames for the listener's own decode (`speech_only`)."""
_END = object()


def speech_only(audio: Audio, vad: VadConfig = VadConfig(), pad: float = PAD_SECONDS) -> Audio:
    """`audio` from `pad` seconds before its first loud frame to `pad` after its last (all of it when none is)."""
    frame = int(vad.frame_seconds * audio.sample_rate)
    loud = (frame_levels(audio.samples, frame) > vad.threshold_dbfs).nonzero()[0]
    if not len(loud):
        return audio
    margin = int(pad * audio.sample_rate)
    start, end = max(0, loud[0] * frame - margin), min(len(audio.samples), (loud[-1] + 1) * frame + margin)
    return Audio(audio.samples[start:end], audio.sample_rate, audio.source)


class BargeIn:
    """Continuous listening in a background thread, with "stop" halting a step (the module docstring)."""

    def __init__(self, source: AudioUtterances, recognizer: Recognizer, parser: Parser) -> None:
        self.source = source
        self.recognizer = recognizer if isinstance(recognizer, SharedRecognizer) else SharedRecognizer(recognizer)
        self.parser = parser
        self.halt = threading.Event()
        """Set by a "stop" heard during the step; cleared when the next step begins."""
        self.moving = threading.Event()
        """Set when the step's first motion polls the halt (the arm started to move)."""
        self.halted_at: float | None = None
        """`time.perf_counter()` when a motion first saw the halt in this step."""
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._context: SceneContext | None = None
        self._armed = False
        self._during: list[tuple[Utterance, HeardDuringStep]] = []
        self.heard: tuple[HeardDuringStep, ...] = ()
        """What was heard during the last step, in order (see the module docstring)."""
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._ended = False

    # -- the loop's side -------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Utterance]:
        if self._thread is None:
            self._thread = threading.Thread(target=self._listen, name="barge-in listener", daemon=True)
            self._thread.start()
        while True:
            item = self._queue.get()
            if item is _END:
                if self._failure is not None:
                    raise MicrophoneUnavailableError(f"listening stopped: {self._failure}; the session ends "
                                                     "here (check the microphone, then start it again)")
                return
            yield item

    def halt_requested(self) -> bool:
        """The halt check a motion polls (`assistant.motion.execution.HaltCheck`)."""
        if self._armed and not self.moving.is_set():
            self.moving.set()
        if self.halt.is_set():
            if self.halted_at is None:
                self.halted_at = time.perf_counter()
            return True
        return False

    @contextmanager
    def step(self, context: SceneContext | None = None) -> Iterator[None]:
        """While the block runs (one step), utterances are decoded as they come and "stop" sets the halt;
        `context`: what the session listens for in this step (`Session.listening_context`; None: any object),
        the control words always among it."""
        with self._lock:
            self.halt.clear()
            self.moving.clear()
            self.halted_at = None
            self._during = []
            self._context = replace(context or SceneContext(), controls=True)  # the control words, always
            self._armed = True
        try:
            yield
        finally:
            with self._lock:
                self._armed = False
                heard, answered = [], self.halted_at is not None
                for utterance, item in self._during:
                    if item.action == HALT and not answered:  # no motion saw it: it is answered on its own
                        item, answered = HeardDuringStep(item.transcript, item.ended_at, STOP, item.decoded_at), True
                    if item.action != HALT:
                        self._queue.put(utterance)
                    heard.append(item)
                self.heard = tuple(heard)
                self._during = []
                if self._ended:
                    self._queue.put(_END)

    def close(self) -> None:
        """Stop listening (the thread ends at the next block) and close the audio source."""
        self.source.closing.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    # -- the listener thread ---------------------------------------------------------------------
    def _listen(self) -> None:
        try:
            for utterance in self.source:
                if self.source.closing.is_set():
                    break
                self._take(utterance)
        except Exception as error:  # the sound card went away mid-session: the loop says so and ends
            self._failure = error
        finally:
            with self._lock:
                self._ended = True
                if not self._armed:  # else the step's end hands on what it heard first, then the end
                    self._queue.put(_END)

    def _take(self, utterance: Utterance) -> None:
        with self._lock:
            armed, context = self._armed, self._context
            if not armed:
                self._queue.put(utterance)
                return
        transcript = self._transcript(utterance, context)
        decoded = time.perf_counter()
        with self._lock:
            if not self._armed:  # the step ended while it was decoded: it is the next utterance
                self._queue.put(utterance)
                return
            stop = self.parser.control(transcript or "") == "stop"
            if stop:
                self.halt.set()
            self._during.append((utterance, HeardDuringStep(transcript, utterance.ended_at, HALT if stop else NEXT,
                                                            decoded)))

    def _transcript(self, utterance: Utterance, context: SceneContext | None) -> str | None:
        """What the session would hear in it (a control word counts even where the decoder hesitates)."""
        heard = understand(speech_only(utterance.audio, self.source.vad), self.recognizer, self.parser, context)
        return heard.recognition.transcript if heard.recognition is not None else None
