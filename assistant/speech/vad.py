"""Energy-based voice activity: is there speech at all, and when has the speaker stopped.

Deliberately simple (frame energy against a fixed floor plus a hangover): it only has to tell
speech from silence for endpointing; telling speech from noise is the recognizer's job.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistant.speech.audio import SAMPLE_RATE, Audio


@dataclass(frozen=True)
class VadConfig:
    frame_seconds: float = 0.03  # analysis frame
    threshold_dbfs: float = -45.0  # a frame louder than this counts as speech
    min_speech_seconds: float = 0.15  # this much speech starts an utterance
    end_silence_seconds: float = 0.7  # this much quiet after speech ends it


def frame_levels(samples: np.ndarray, frame: int) -> np.ndarray:
    """RMS level of each full frame in dBFS."""
    n = len(samples) // frame
    if n == 0:
        return np.zeros(0)
    x = samples[: n * frame].astype(np.float64).reshape(n, frame) / 32768.0
    return 10.0 * np.log10(np.mean(x**2, axis=1) + 1e-12)


def contains_speech(audio: Audio, config: VadConfig = VadConfig()) -> bool:
    """True when at least `min_speech_seconds` of frames are above the threshold."""
    frame = int(config.frame_seconds * audio.sample_rate)
    loud = frame_levels(audio.samples, frame) > config.threshold_dbfs
    return loud.sum() * config.frame_seconds >= config.min_speech_seconds


def speech_seconds(audio: Audio, config: VadConfig = VadConfig()) -> float:
    """Seconds from the first to the last frame above the threshold (0 when none is)."""
    frame = int(config.frame_seconds * audio.sample_rate)
    loud = np.flatnonzero(frame_levels(audio.samples, frame) > config.threshold_dbfs)
    return 0.0 if len(loud) == 0 else (loud[-1] - loud[0] + 1) * config.frame_seconds


class Endpointer:
    """Feed frames as they arrive; `done` turns true once speech started and then stopped."""

    def __init__(self, config: VadConfig = VadConfig(), sample_rate: int = SAMPLE_RATE) -> None:
        self.config = config
        self.frame = int(config.frame_seconds * sample_rate)
        self._speech = 0.0
        self._quiet = 0.0
        self.started = False
        self.done = False

    def push(self, samples: np.ndarray) -> None:
        for level in frame_levels(samples, self.frame):
            if level > self.config.threshold_dbfs:
                self._speech += self.config.frame_seconds
                self._quiet = 0.0
                self.started = self.started or self._speech >= self.config.min_speech_seconds
            else:
                self._quiet += self.config.frame_seconds
                if not self.started:
                    self._speech = 0.0
                elif self._quiet >= self.config.end_silence_seconds:
                    self.done = True
