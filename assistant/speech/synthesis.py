"""Spoken instructions from text: a synthesizer family speaks, sox makes 16 kHz mono 16-bit WAV.

Families: `espeak` (espeak-ng), `festival-ked` (festival's diphone voice ked, festvox-kdlpc16k) and
`festival-slt` (festival's HTS voice slt, festvox-us-slt-hts, much closer to natural speech). Study
replays, the evaluations that hear synthesized speech (`eval referring --speech audio`) and the
multi-family corpus (scripts/make_voice_corpus.py) share this code, so a replay "in festival-slt"
hears the same synthesis as the corpus family held out in `bench asr --hold-out festival-slt`.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistant.errors import UsageError
from assistant.speech.errors import EngineUnavailableError

SAMPLE_RATE = 16000
FAMILIES = ("espeak", "festival-ked", "festival-slt")
FESTIVAL_VOICES = {"festival-ked": "ked_diphone", "festival-slt": "cmu_us_slt_arctic_hts"}
_PACKAGES = {"espeak": "espeak-ng sox", "festival-ked": "festival festvox-kdlpc16k sox",
             "festival-slt": "festival festvox-us-slt-hts sox"}
_TRIM = ("silence", "1", "0.02", "0.5%", "reverse", "silence", "1", "0.02", "0.5%", "reverse", "pad", "0.25", "0.25")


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


def check_family(family: str) -> None:
    """Refuse (UsageError, exit 2) a family that is not one of FAMILIES."""
    if family not in FAMILIES:
        raise UsageError(f"--voice {family!r}: choose one of {', '.join(FAMILIES)}")


def check_tools(family: str = "espeak") -> None:
    check_family(family)
    tools = ("espeak-ng", "sox") if family == "espeak" else ("text2wave", "sox")
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        raise EngineUnavailableError(f"--speech audio needs {' and '.join(missing)}: apt-get install -y "
                                     f"{_PACKAGES[family]} (or replay with --speech text)")


def _run(cmd: list[str], what: str) -> None:
    try:
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    except subprocess.CalledProcessError as error:
        raise EngineUnavailableError(f"speech synthesis failed for {what}: "
                                     f"{error.stderr.decode(errors='replace').strip()}") from None


def _to_wav(raw: Path, out: Path, effects: list[str], what: str) -> None:
    """16 kHz mono 16-bit, `effects` (sox), leading and trailing silence cut, 0.25 s padding."""
    _run(["sox", "-R", str(raw), "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(out), *effects, *_TRIM], what)


def espeak(text: str, name: str, speed: int, pitch: int, out: Path) -> Path:
    """espeak-ng voice `name` at `speed` words per minute and `pitch` (0-99) into `out`."""
    out.parent.mkdir(parents=True, exist_ok=True)
    raw = out.with_suffix(".raw.wav")
    try:
        _run(["espeak-ng", "-v", name, "-s", str(speed), "-p", str(pitch), "-w", str(raw), text], f"voice {name!r}")
        _to_wav(raw, out, [], f"voice {name!r}")
    finally:
        raw.unlink(missing_ok=True)
    return out


def festival(text: str, family: str, tempo: float, cents: int, out: Path) -> Path:
    """Festival's voice of `family` (text2wave), then sox `tempo` (1: none) and `pitch` in cents (0: none)."""
    voice = FESTIVAL_VOICES[family]
    out.parent.mkdir(parents=True, exist_ok=True)
    raw, text_file = out.with_suffix(".raw.wav"), out.with_suffix(".txt")
    try:
        text_file.write_text(text + "\n")
        _run(["text2wave", "-eval", f"(voice_{voice})", "-o", str(raw), str(text_file)], f"festival voice {voice}")
        effects = (["tempo", "-s", f"{tempo:g}"] if tempo != 1.0 else []) + (["pitch", str(cents)] if cents else [])
        _to_wav(raw, out, effects, f"festival voice {voice}")
    finally:
        raw.unlink(missing_ok=True)
        text_file.unlink(missing_ok=True)
    return out


def festival_variant(voice: Voice, speed: int) -> tuple[float, int]:
    """A participant's espeak speed and pitch as a festival tempo and pitch shift: `speed` against the
    default 155 wpm (clipped to 0.8-1.25, about the corpus's 0.85-1.15) and pitch 0-99 as -200..+200 cents."""
    tempo = round(min(max(speed / DEFAULT_VOICE.speed, 0.8), 1.25), 2)
    cents = int(round((voice.pitch - 50) * 4))
    return tempo, cents


def synthesize(text: str, voice: Voice, speed: int, out: Path, family: str = "espeak") -> Path:
    """Speak `text` into `out`: in espeak, `voice` at `speed` words per minute; in a festival family,
    that family's voice with the participant's speed and pitch as a variant (`festival_variant`)."""
    check_family(family)
    if family == "espeak":
        return espeak(text, voice.name, speed, voice.pitch, out)
    tempo, cents = festival_variant(voice, speed)
    return festival(text, family, tempo, cents, out)
