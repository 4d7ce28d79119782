"""Spoken instructions from text: espeak-ng speaks, sox makes 16 kHz mono 16-bit WAV (as scripts/make_recordings.py).

Study replays and the evaluations that hear synthesized speech (`eval referring --speech audio`) share it.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistant.speech.errors import EngineUnavailableError

SAMPLE_RATE = 16000


@dataclass(frozen=True)
class Voice:
    """An espeak-ng voice (`espeak-ng --voices`), its speed in words per minute and its pitch (0-99)."""

    name: str
    speed: int
    pitch: int

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "speed": self.speed, "pitch": self.pitch}


DEFAULT_VOICE = Voice("en-us", 155, 50)
"""The voice of trials whose participant names none."""


def check_tools() -> None:
    missing = [tool for tool in ("espeak-ng", "sox") if shutil.which(tool) is None]
    if missing:
        raise EngineUnavailableError(f"--speech audio needs {' and '.join(missing)}: apt-get install -y espeak-ng sox "
                                     "(or replay with --speech text)")


def synthesize(text: str, voice: Voice, speed: int, out: Path) -> Path:
    """Speak `text` in `voice` at `speed` words per minute into `out` (silence trimmed, 0.25 s padding)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    raw = out.with_suffix(".raw.wav")
    try:
        subprocess.run(["espeak-ng", "-v", voice.name, "-s", str(speed), "-p", str(voice.pitch), "-w", str(raw), text],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        subprocess.run(["sox", "-R", str(raw), "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(out),
                        "silence", "1", "0.02", "0.5%", "reverse", "silence", "1", "0.02", "0.5%", "reverse",
                        "pad", "0.25", "0.25"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    except subprocess.CalledProcessError as error:
        raise EngineUnavailableError(f"speech synthesis failed for voice {voice.name!r}: "
                                     f"{error.stderr.decode(errors='replace').strip()}") from None
    finally:
        raw.unlink(missing_ok=True)
    return out
