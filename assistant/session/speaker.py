"""Spoken replies through espeak-ng, and speech synthesized for tests and the speech condition of chains.

    speaker = Speaker.open(out_dir)        # notes say what it will do (or why it cannot)
    speaker.say("Done: the can is on the plate.")

espeak-ng speaks through the sound card when there is one (`espeak-ng TEXT`); without one (no
ALSA card in /proc/asound/cards, as on a server) each reply is written to a WAV file instead
(`espeak-ng -w FILE`), in `--out DIR/replies/` (or a temporary folder), and a note says where.
Without espeak-ng the session goes on in text, and a note says how to install it.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from assistant.errors import AssistantError
from assistant.speech.audio import Audio, read_wav

ESPEAK = "espeak-ng"
INSTALL = "install espeak-ng (Debian/Ubuntu: apt-get install espeak-ng) to hear them"


class SynthesisError(AssistantError):
    """espeak-ng is missing or failed (exit 6, a tool this machine lacks)."""

    exit_code = 6


def espeak_path() -> str | None:
    return shutil.which(ESPEAK)


def has_sound_card(cards: Path = Path("/proc/asound/cards")) -> bool:
    """Does ALSA list a sound card? ("--- no soundcards ---" or no file: none)."""
    try:
        text = cards.read_text()
    except OSError:
        return False
    return bool(text.strip()) and "no soundcards" not in text


class Speaker:
    """Says replies aloud, or writes them to WAV files where nothing can play them."""

    def __init__(self, program: str | None, folder: Path | None, notes: list[str]) -> None:
        self.program = program
        self.folder = folder
        """None: played on the sound card; else where the replies' WAV files go."""
        self.notes = notes
        self.count = 0
        self.files: list[Path] = []

    @classmethod
    def open(cls, out: Path | None, program: str | None = None, sound_card: bool | None = None) -> "Speaker":
        program = program if program is not None else espeak_path()
        if program is None or not Path(program).exists() and shutil.which(program) is None:
            return cls(None, None, [f"--speak: {ESPEAK} is not installed, so replies are printed only; {INSTALL}"])
        card = has_sound_card() if sound_card is None else sound_card
        if card:
            return cls(program, None, [])
        folder = (out / "replies") if out is not None else Path(tempfile.mkdtemp(prefix="assistant-replies-"))
        folder.mkdir(parents=True, exist_ok=True)
        return cls(program, folder, [f"--speak: no sound card here; {ESPEAK} writes each reply to {folder}/NNN.wav"])

    @property
    def available(self) -> bool:
        return self.program is not None

    def say(self, text: str) -> Path | None:
        """Speak `text` (or write it to the next WAV file, returned); nothing without espeak-ng."""
        if self.program is None:
            return None
        self.count += 1
        if self.folder is None:
            subprocess.run([self.program, text], check=False, capture_output=True, timeout=60)
            return None
        path = self.folder / f"{self.count:03d}.wav"
        subprocess.run([self.program, "-w", str(path), text], check=False, capture_output=True, timeout=60)
        if path.exists():
            self.files.append(path)
            return path
        return None


def synthesize(text: str, path: Path, voice: str = "en-us", speed: int = 150, program: str | None = None) -> Audio:
    """`text` spoken by espeak-ng into `path` (WAV) and read back at 16 kHz mono: a synthesized utterance."""
    program = program or espeak_path()
    if program is None:
        raise SynthesisError(f"{ESPEAK} is not installed: synthesized speech needs it ({INSTALL.split(' to ')[0]})")
    result = subprocess.run([program, "-v", voice, "-s", str(speed), "-w", str(path), text], capture_output=True,
                            text=True, timeout=60)
    if result.returncode != 0 or not Path(path).exists():
        raise SynthesisError(f"{ESPEAK} could not synthesize {text!r}: {result.stderr.strip()[:200]}")
    return read_wav(path)
