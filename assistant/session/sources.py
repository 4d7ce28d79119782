"""Where a session's utterances come from: typed lines, the microphone, or WAV files played as one.

    for utterance in TextSource(sys.stdin, "standard input"): ...
    for utterance in AudioUtterances(MicrophoneStream()): ...            # --mic, continuous
    for utterance in AudioUtterances(WavPlayback([a.wav, b.wav])): ...   # the same loop, from files

The microphone loop is the endpointing of `assistant.speech.microphone.record_utterance`, run
again after each utterance: blocks of 0.1 s go through the energy `Endpointer` until speech
started and stopped, and that stretch is one utterance. `WavPlayback` hands out the blocks of
WAV files, with silence between them, exactly as the sound card would, so the loop that
`--mic` runs is tested without a microphone. A clip can wait for a cue (a `threading.Event`:
"the arm started moving", "the assistant is listening again"), the room staying quiet until then,
and the blocks can come at the sound card's pace (`realtime`): a "stop" then arrives while the arm
moves, as it would from a person watching it (`assistant.session.barge_in`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TextIO

import numpy as np

from assistant.speech.audio import SAMPLE_RATE, Audio, read_wav
from assistant.speech.errors import MicrophoneUnavailableError
from assistant.speech.vad import Endpointer, VadConfig

BLOCK_SECONDS = 0.1


@dataclass(frozen=True)
class Utterance:
    """One thing said or typed: the text (typed) or the audio (spoken), and where it came from."""

    text: str | None
    audio: Audio | None
    where: str
    ended_at: float
    """`time.perf_counter()` when the utterance was complete (end of the line, end of speech)."""


class TextSource:
    """One utterance per non-empty line; lines starting with "#" are comments (scripts)."""

    def __init__(self, lines: Iterable[str], name: str) -> None:
        self._lines = lines
        self.name = name

    def __iter__(self) -> Iterator[Utterance]:
        for number, line in enumerate(self._lines, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            yield Utterance(text, None, f"{self.name} line {number}", time.perf_counter())


class BlockStream(Protocol):
    """Audio as a sound card delivers it: 16 kHz mono int16 blocks; None when the stream has ended."""

    def read(self, samples: int) -> np.ndarray | None: ...

    def close(self) -> None: ...


class MicrophoneStream:
    """The default input device through PortAudio (sounddevice), opened once for the whole session."""

    def __init__(self, device: int | str | None = None) -> None:
        from assistant.speech.microphone import _sounddevice, input_devices

        instead = "; use --script FILE or type the instructions instead"
        try:
            sd = _sounddevice(instead)
        except ImportError:
            raise MicrophoneUnavailableError("cannot use the microphone: the sounddevice package is not installed "
                                             "(pip install sounddevice; it needs PortAudio: apt-get install "
                                             f"libportaudio2){instead}") from None
        if not input_devices(instead):
            raise MicrophoneUnavailableError("no audio input device found (PortAudio sees none, e.g. no sound card); "
                                             "plug in a microphone, or use --script FILE or standard input")
        try:
            self._stream = sd.InputStream(samplerate=SAMPLE_RATE, channels=1, dtype="int16", device=device)
            self._stream.start()
        except sd.PortAudioError as error:
            raise MicrophoneUnavailableError(f"cannot open the microphone: {error}{instead}") from None

    def read(self, samples: int) -> np.ndarray | None:
        data, _overflowed = self._stream.read(samples)
        return data[:, 0].copy()

    def close(self) -> None:
        self._stream.close()


class WavPlayback:
    """WAV files played as a microphone would hear them: `gap` seconds of silence, then each file, in blocks.

    `cues[i]`: clip i (and the gap before it) is played only once that event is set; until then each
    read is a block of room noise, a block's time apart. `realtime`: blocks come no faster than a
    sound card gives them (else as fast as they are read). The cues may be filled in after the
    playback is made (`cues` is a dict).
    """

    def __init__(self, paths: Iterable[Path], gap: float = 0.6, noise_dbfs: float = -70.0, seed: int = 0,
                 cues: dict[int, threading.Event] | None = None, realtime: bool = False) -> None:
        self._clips = [read_wav(path) for path in paths]
        self._gap = int(gap * SAMPLE_RATE)
        self._noise = 32768 * 10 ** (noise_dbfs / 20)
        self._rng = np.random.default_rng(seed)
        self._buffer = np.zeros(0, np.int16)
        self._next = 0
        self.cues: dict[int, threading.Event] = dict(cues or {})
        self.realtime = realtime
        self._due: float | None = None
        self._closed = threading.Event()

    def _waiting(self) -> threading.Event | None:
        """The cue the next clip waits for, while it is not set."""
        cue = self.cues.get(self._next)
        return cue if cue is not None and not cue.is_set() and not self._closed.is_set() else None

    def read(self, samples: int) -> np.ndarray | None:
        cue = self._waiting() if not len(self._buffer) else None
        if cue is not None:
            cue.wait(samples / SAMPLE_RATE)  # the room is quiet meanwhile; the clock starts again after
            self._due = None
            return self._rng.normal(0, self._noise, samples).astype(np.int16)
        block = self._read(samples)
        if self.realtime and block is not None:
            now = time.perf_counter()
            self._due = max(self._due or now, now - 0.2) + len(block) / SAMPLE_RATE
            time.sleep(max(0.0, self._due - now))
        return block

    def _read(self, samples: int) -> np.ndarray | None:
        while len(self._buffer) < samples and self._next < len(self._clips) and self._waiting() is None:
            silence = self._rng.normal(0, self._noise, self._gap).astype(np.int16)
            self._buffer = np.concatenate([self._buffer, silence, self._clips[self._next].samples.astype(np.int16)])
            self._next += 1
        if len(self._buffer) < samples and self._next == len(self._clips):  # after the last clip the room goes
            tail = self._rng.normal(0, self._noise, 2 * self._gap).astype(np.int16)  # quiet, once; then it ends
            self._buffer = np.concatenate([self._buffer, tail])
            self._next += 1
        if not len(self._buffer):
            return None
        block, self._buffer = self._buffer[:samples], self._buffer[samples:]
        return block

    def close(self) -> None:
        self._closed.set()
        self._buffer = np.zeros(0, np.int16)
        self._next = len(self._clips) + 1


class AudioUtterances:
    """Continuous listening: each utterance is endpointed from the stream, then it listens again.

    `closing`: once set, listening ends at the next block (a listener thread is being shut down).
    """

    def __init__(self, stream: BlockStream, name: str = "microphone", vad: VadConfig = VadConfig(),
                 max_seconds: float = 12.0) -> None:
        self.stream = stream
        self.name = name
        self.vad = vad
        self.max_seconds = max_seconds
        self.closing = threading.Event()

    def __iter__(self) -> Iterator[Utterance]:
        block = int(BLOCK_SECONDS * SAMPLE_RATE)
        count = 0
        try:
            while True:
                endpointer = Endpointer(self.vad, SAMPLE_RATE)
                blocks: list[np.ndarray] = []
                ended = False
                while not endpointer.done:
                    data = None if self.closing.is_set() else self.stream.read(block)
                    if data is None:
                        ended = True
                        break
                    endpointer.push(data)
                    if endpointer.started:
                        blocks.append(data)
                    elif blocks or len(data):  # keep a little lead-in before the speech starts
                        blocks = [*blocks[-2:], data]
                    if len(blocks) * BLOCK_SECONDS > self.max_seconds:
                        break
                if endpointer.started and blocks:
                    count += 1
                    yield Utterance(None, Audio(np.concatenate(blocks), SAMPLE_RATE, f"{self.name} utterance {count}"),
                                    f"{self.name} utterance {count}", time.perf_counter())
                if ended:
                    return
        finally:
            self.stream.close()
