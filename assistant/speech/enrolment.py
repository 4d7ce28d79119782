"""Enrolment: a person reads prompted sentences aloud, and gets an adaptation set of their own voice.

`assistant train asr` adapts the acoustic model to whoever speaks in a recordings folder; this
makes that folder for a real speaker: instruction prompts from the grammar (phrased like
recordings/) and a few off-topic ones, which the adaptation uses to calibrate rejection. Each
take is written as a 16 kHz WAV and appended to manifest.jsonl (flushed and fsynced) at once, so
an interrupted session loses nothing and the same command resumes at the next prompt.
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.io import wavfile

from assistant.errors import UsageError
from assistant.language.grammar import Vocabulary
from assistant.speech.audio import SAMPLE_RATE, Audio
from assistant.speech.errors import NoSpeechError
from assistant.speech.prompts import EnrolmentSettings, instruction_sentences

SETTINGS_FILE = "enrolment.json"
OFF_TOPIC_PROMPTS = (
    "what time is it",
    "good morning",
    "tell me something about the weather",
    "thank you very much",
    "i am going to the kitchen now",
    "where did i leave my glasses",
    "turn on the radio please",
    "that was not what i meant",
    "how long will this take",
    "the coffee is still hot",
    "see you tomorrow",
    "can you play some music",
)
TRIES_PER_PROMPT = 3


@dataclass(frozen=True)
class Prompt:
    """A sentence to read; `relation` is None for an off-topic prompt (a negative)."""

    text: str
    subject: str | None = None
    reference: str | None = None
    relation: str | None = None


@dataclass(frozen=True)
class EnrolmentResult:
    recorded_before: int
    recorded_now: int
    total: int
    manifest: Path

    @property
    def complete(self) -> bool:
        return self.recorded_before + self.recorded_now == self.total


def enrolment_prompts(vocabulary: Vocabulary, settings: EnrolmentSettings) -> list[Prompt]:
    """The instruction prompts, with the off-topic ones spread evenly among them."""
    if settings.sentences < 1 or not 0 <= settings.negatives <= len(OFF_TOPIC_PROMPTS):
        raise UsageError(f"--sentences must be >= 1 and --negatives 0..{len(OFF_TOPIC_PROMPTS)}")
    rng = random.Random(settings.seed)
    prompts = [Prompt(**item) for item in instruction_sentences(vocabulary, settings.sentences, rng)]
    off_topic = rng.sample(OFF_TOPIC_PROMPTS, settings.negatives)
    step = len(prompts) // (len(off_topic) + 1) if off_topic else 0
    for k, text in enumerate(off_topic):
        prompts.insert((k + 1) * step + k, Prompt(text))
    return prompts


def _check_or_write_settings(out: Path, settings: EnrolmentSettings) -> None:
    path = out / SETTINGS_FILE
    if path.exists():
        old = json.loads(path.read_text(encoding="utf-8"))
        if old != settings.to_json():
            raise UsageError(f"{out} holds an enrolment with other settings ({old}); "
                             "rerun with those, or use another --out folder")
        return
    path.write_text(json.dumps(settings.to_json()) + "\n", encoding="utf-8")


def recorded_files(out: Path) -> set[str]:
    """Files already in the folder's manifest; a torn last line (a kill mid-write) is cut away."""
    path = out / "manifest.jsonl"
    if not path.exists():
        return set()
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        path.write_bytes(data)
    files = set()
    for line in data.decode("utf-8").splitlines():
        try:
            files.add(json.loads(line)["file"])
        except (json.JSONDecodeError, KeyError):
            raise UsageError(f"{path}: a line that is not a manifest row: {line[:60]!r}") from None
    return files


def enrol(
    out: Path,
    vocabulary: Vocabulary,
    settings: EnrolmentSettings,
    record: Callable[[], Audio],
    show: Callable[[int, int, Prompt], None],
    voice: str = "enrolled",
) -> EnrolmentResult:
    """Prompt, record and save every prompt not yet recorded in `out`, in order.

    `record` returns one utterance (the microphone, or anything else that yields Audio); when it
    hears nothing (NoSpeechError) the prompt is shown again, up to TRIES_PER_PROMPT times.
    """
    prompts = enrolment_prompts(vocabulary, settings)
    out.mkdir(parents=True, exist_ok=True)
    _check_or_write_settings(out, settings)
    done = recorded_files(out)
    before = sum(f"enrol_{i:04d}.wav" in done for i in range(len(prompts)))
    now = 0
    with open(out / "manifest.jsonl", "a", encoding="utf-8") as manifest:
        for index, prompt in enumerate(prompts):
            name = f"enrol_{index:04d}.wav"
            if name in done:
                continue
            for attempt in range(TRIES_PER_PROMPT):
                show(index, len(prompts), prompt)
                try:
                    audio = record()
                    break
                except NoSpeechError:
                    if attempt == TRIES_PER_PROMPT - 1:
                        raise NoSpeechError(
                            f"nothing heard for prompt {index + 1} after {TRIES_PER_PROMPT} tries; "
                            "rerun the same command to continue from there") from None
            if audio.sample_rate != SAMPLE_RATE:
                raise UsageError(f"recorded audio must be {SAMPLE_RATE} Hz, got {audio.sample_rate}")
            wavfile.write(out / name, SAMPLE_RATE, np.asarray(audio.samples, dtype=np.int16))
            row = {"file": name, "text": prompt.text, "subject": prompt.subject, "reference": prompt.reference,
                   "relation": prompt.relation, "voice": voice, "speed": None, "pitch": None,
                   "noise": None, "snr_db": None, "set": "enrolment"}
            manifest.write(json.dumps(row) + "\n")
            manifest.flush()
            os.fsync(manifest.fileno())
            now += 1
    return EnrolmentResult(before, now, len(prompts), out / "manifest.jsonl")
