"""Audio as the recognizers want it: 16 kHz mono int16, read from any PCM or float WAV file."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.io import wavfile

from assistant.speech.errors import AudioInputError

SAMPLE_RATE = 16000


@dataclass(frozen=True)
class Audio:
    """Mono int16 samples at `sample_rate` Hz; `source` names where they came from (for messages)."""

    samples: np.ndarray
    sample_rate: int = SAMPLE_RATE
    source: str = ""

    @property
    def seconds(self) -> float:
        return len(self.samples) / self.sample_rate

    def pcm16(self) -> bytes:
        """Little-endian 16-bit PCM, the raw format both engines accept."""
        return self.samples.astype("<i2").tobytes()


def to_mono_16k(samples: np.ndarray, sample_rate: int, source: str = "") -> Audio:
    """Scale any integer or float format to [-1, 1], mix channels down, resample to 16 kHz."""
    x = np.asarray(samples)
    if x.dtype == np.uint8:  # 8-bit WAV is unsigned, centred on 128
        y = (x.astype(np.float64) - 128.0) / 128.0
    elif np.issubdtype(x.dtype, np.integer):
        y = x.astype(np.float64) / float(np.iinfo(x.dtype).max + 1)
    else:
        y = x.astype(np.float64)
    if y.ndim == 2:
        y = y.mean(axis=1)
    if sample_rate != SAMPLE_RATE:
        g = math.gcd(SAMPLE_RATE, int(sample_rate))
        from scipy.signal import resample_poly  # 0.7 s to import: only when resampling

        y = resample_poly(y, SAMPLE_RATE // g, int(sample_rate) // g)
    y = np.clip(np.nan_to_num(y), -1.0, 32767 / 32768)
    return Audio(np.round(y * 32768).astype(np.int16), SAMPLE_RATE, source)


def read_wav(path: Path | str) -> Audio:
    """Read a WAV file as 16 kHz mono; a clear AudioInputError for anything else."""
    path = Path(path)
    if path.is_dir():
        raise AudioInputError(f"{path} is a folder; give a WAV file in it (e.g. {path / 'instruction.wav'})")
    if not path.is_file():
        raise AudioInputError(f"audio file not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", wavfile.WavFileWarning)
            rate, samples = wavfile.read(path)
    except (ValueError, OSError, EOFError) as error:
        raise AudioInputError(
            f"cannot read {path} as a WAV file ({error}); give a PCM or float .wav file, "
            "e.g. convert with: sox input.mp3 -r 16000 -c 1 output.wav"
        ) from None
    if samples.size == 0 or rate <= 0:
        raise AudioInputError(f"{path} contains no audio samples")
    return to_mono_16k(samples, rate, str(path))
