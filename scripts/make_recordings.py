#!/usr/bin/env python3
"""Regenerate recordings/ (synthetic spoken instructions + negatives) and its manifest, deterministically.

Why synthetic: the regression tests need audio whose transcript is known exactly and that anyone
can rebuild. espeak-ng (several English voices, variants, speeds and pitches) speaks sentences
built from grammar/vocabulary.toml so that every verb, object phrase and relation phrase occurs;
sox resamples to 16 kHz mono 16-bit, trims silence and synthesises noise (`sox -R`, repeatable),
which is mixed in at a chosen SNR. Negatives (silence, noise only, off-topic speech) must be
rejected by the recognizer.

    apt-get install -y espeak-ng sox
    python scripts/make_recordings.py            # writes recordings/*.wav + recordings/manifest.jsonl
    python scripts/make_recordings.py --adaptation   # recordings/adaptation/ (not committed, ~90 MB)

The adaptation set (`--adaptation`) is what `assistant train asr` adapts PocketSphinx's acoustic
model on: the same voices, speeds, pitches and noises as the main set, saying other sentences
(none equal to a sentence of recordings/ or recordings/stress/), plus negatives of their own that
calibrate the rejection threshold. It is never scored.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.io import wavfile

from assistant.language import load_vocabulary
from assistant.speech.prompts import instruction_sentences

SEED = 20261213
SAMPLE_RATE = 16000
N_POSITIVE = 168
# US and British English, male and female variants. The strong regional voices
# (en-gb-x-gbclan, en-029, en-gb-scotland) are kept out of the main set and written, with
# --stress, as a separate, small stress subset (recordings/stress/): PocketSphinx's US model gets
# only a minority of them right; it is reported separately and never counted in the main accuracy.
VOICES = (
    "en-us", "en-us+m3", "en-us+f2", "en-us+m7", "en-us+f4", "en-us+m1",
    "en", "en-gb+m2", "en-gb+f3", "en-gb-x-rp+m5", "en+f1", "en-gb+m6",
)
STRESS_VOICES = ("en-gb-x-gbclan", "en-029", "en-gb-scotland")
N_STRESS_PER_VOICE = 6
SPEEDS = (140, 155, 170, 185)        # words per minute
PITCHES = (35, 50, 65)               # espeak-ng 0..99
NOISES = (None, None, ("whitenoise", 20), ("pinknoise", 15), ("brownnoise", 10), ("pinknoise", 20))
OFF_TOPIC = (
    "what is the weather like today",
    "tell me a joke",
    "good morning how are you",
    "turn on the lights in the kitchen",
    "the quick brown fox jumps over the lazy dog",
    "i would like a cup of coffee",
    "what time is it",
    "thank you very much",
)
# Added later (appended after the original 182 files, drawn from their own random stream so every
# earlier file stays byte-identical): near-miss and off-topic negatives for an honest rejection
# threshold. Half calibrate the threshold, the other half measure it (assistant bench asr).
NEAR_MISS = (
    "what time is it now",
    "place the",
    "bring me coffee",
    "the ball",
    "box bowl book",
    "put the spoon on the plate",
    "place the hammer in the box",
    "move the fork to the left of the cup",
    "could you open the door",
    "set an alarm for seven",
    "put it there",
    "the duck and the bottle",
    "drop everything",
    "play some music please",
    "move the chair behind the table",
    "put the knife into the basket",
    "where is my phone",
    "robot please stop",
    "place the ball on top",
    "how far is the moon",
    "put the pencil in front of the mug",
    "set the table for dinner",
    "call my mother",
    "the cube is red",
)


# The adaptation set: ADAPTATION_ROUNDS x N_POSITIVE sentences drawn like the main set's (own
# seeds), and negatives that are none of OFF_TOPIC or NEAR_MISS.
ADAPTATION_SEED = SEED + 100
ADAPTATION_ROUNDS = 6
ADAPTATION_NEGATIVES = (
    "what is on the table",
    "bring me the newspaper",
    "place the cup",
    "put the fork in the drawer",
    "move the lamp to the left of the sofa",
    "the mug is blue",
    "open the window please",
    "put it down",
    "robot wait a moment",
    "can you hear me",
    "the box and the bowl",
    "how are you today",
    "turn off the radio",
    "put the pen behind the book",
    "move the plate",
    "stop moving",
    "where are my keys",
    "left of the box",
    "set a timer for ten minutes",
    "i like red apples",
    "please repeat that",
    "drop the glass into the sink",
    "put the bottle",
    "could you help me with this",
)


def run(*cmd: str) -> None:
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def synthesize(text: str, voice: str, speed: int, pitch: int, out: Path, tmp: Path) -> np.ndarray:
    """espeak-ng -> sox (16 kHz mono, silence trimmed, 0.25 s padding) -> int16 samples."""
    raw = tmp / "raw.wav"
    run("espeak-ng", "-v", voice, "-s", str(speed), "-p", str(pitch), "-w", str(raw), text)
    run("sox", "-R", str(raw), "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(out),
        "silence", "1", "0.02", "0.5%", "reverse", "silence", "1", "0.02", "0.5%", "reverse",
        "pad", "0.25", "0.25")
    return wavfile.read(out)[1]


def noise(kind: str, seconds: float, tmp: Path) -> np.ndarray:
    """Repeatable sox noise of `kind` (whitenoise, pinknoise, brownnoise), float in [-1, 1]."""
    path = tmp / f"{kind}.wav"
    run("sox", "-R", "-n", "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(path),
        "synth", f"{seconds:.3f}", kind)
    return wavfile.read(path)[1].astype(np.float64) / 32768.0


def mix(speech: np.ndarray, noise_signal: np.ndarray, snr_db: float) -> np.ndarray:
    """Add noise scaled so that speech power / noise power = snr_db (speech power over the file)."""
    s = speech.astype(np.float64) / 32768.0
    n = noise_signal[: len(s)]
    gain = np.sqrt(np.mean(s**2) / (np.mean(n**2) * 10 ** (snr_db / 10)))
    y = s + gain * n
    y *= min(1.0, 0.98 / np.max(np.abs(y)))
    return np.round(y * 32767).astype(np.int16)


def positive_sentences(rng: random.Random) -> list[dict]:
    """N_POSITIVE sentences cycling through every verb, relation phrase and object phrase."""
    return instruction_sentences(load_vocabulary(), N_POSITIVE, rng)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: recordings/, or recordings/stress/ with --stress, "
                             "recordings/adaptation/ with --adaptation)")
    parser.add_argument("--adaptation", action="store_true",
                        help="write the adaptation set instead (recordings/adaptation/): "
                             f"{ADAPTATION_ROUNDS} x {N_POSITIVE} other sentences and "
                             f"{len(ADAPTATION_NEGATIVES) + 4} negatives, for `assistant train asr`")
    parser.add_argument("--stress", action="store_true",
                        help=f"write the stress subset instead: {N_STRESS_PER_VOICE} clean positives "
                             f"for each of {', '.join(STRESS_VOICES)}")
    args = parser.parse_args(argv)
    recordings = Path(__file__).resolve().parents[1] / "recordings"
    if args.out is None:
        args.out = recordings / "stress" if args.stress else recordings / "adaptation" if args.adaptation else recordings
    for tool in ("espeak-ng", "sox"):
        if shutil.which(tool) is None:
            print(f"error: {tool} not found; run: apt-get install -y espeak-ng sox", file=sys.stderr)
            return 2
    if args.stress:
        return write_stress(args.out)
    if args.adaptation:
        return write_adaptation(args.out, recordings)
    rng = random.Random(SEED)
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("*.wav"):
        old.unlink()
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        items = positive_sentences(rng)
        items += [{"text": t, "subject": None, "reference": None, "relation": None} for t in OFF_TOPIC]
        for i, item in enumerate(items):
            voice, speed, pitch = rng.choice(VOICES), rng.choice(SPEEDS), rng.choice(PITCHES)
            noise_spec = rng.choice(NOISES)
            kind = "pos" if item["relation"] else "neg"
            name = f"{kind}_{i:03d}.wav"
            path = args.out / name
            spoken(item["text"], voice, speed, pitch, noise_spec, path, tmp)
            rows.append({"file": name, **item, "voice": voice, "speed": speed, "pitch": pitch,
                         "noise": noise_spec[0] if noise_spec else None,
                         "snr_db": noise_spec[1] if noise_spec else None})
        # Non-speech negatives: digital silence, and noise alone at two loudness levels.
        for j, (noise_kind, level) in enumerate((
            (None, 0.0), ("whitenoise", 0.05), ("pinknoise", 0.1), ("brownnoise", 0.3),
            ("pinknoise", 0.3), ("whitenoise", 0.2),
        )):
            name = f"neg_{len(items) + j:03d}.wav"
            seconds = 2.0
            signal = np.zeros(int(seconds * SAMPLE_RATE)) if noise_kind is None else (
                level * noise(noise_kind, seconds, tmp) / np.max(np.abs(noise(noise_kind, seconds, tmp))))
            wavfile.write(args.out / name, SAMPLE_RATE, np.round(signal * 32767).astype(np.int16))
            rows.append({"file": name, "text": "", "subject": None, "reference": None,
                         "relation": None, "voice": None, "speed": None, "pitch": None,
                         "noise": noise_kind or "silence", "snr_db": None})
        # Near-miss negatives, appended with their own random stream (earlier files unchanged).
        extra = random.Random(SEED + 2)
        for j, text in enumerate(NEAR_MISS):
            voice, speed, pitch = extra.choice(VOICES), extra.choice(SPEEDS), extra.choice(PITCHES)
            noise_spec = extra.choice(NOISES)
            name = f"neg_{len(rows):03d}.wav"
            path = args.out / name
            spoken(text, voice, speed, pitch, noise_spec, path, tmp)
            rows.append({"file": name, "text": text, "subject": None, "reference": None,
                         "relation": None, "voice": voice, "speed": speed, "pitch": pitch,
                         "noise": noise_spec[0] if noise_spec else None,
                         "snr_db": noise_spec[1] if noise_spec else None, "set": "near_miss"})
    with open(args.out / "manifest.jsonl", "w", encoding="utf-8") as manifest:
        for row in rows:
            manifest.write(json.dumps(row) + "\n")
    total = sum(p.stat().st_size for p in args.out.glob("*.wav"))
    print(f"wrote {len(rows)} recordings ({total / 1e6:.1f} MB) and manifest.jsonl to {args.out}")
    return 0


def spoken(text: str, voice: str, speed: int, pitch: int, noise_spec, path: Path, tmp: Path) -> None:
    """Synthesize `text` to `path`, with the noise of `noise_spec` (kind, SNR) mixed in if given."""
    speech = synthesize(text, voice, speed, pitch, path, tmp)
    if noise_spec is not None:
        noise_kind, snr = noise_spec
        wavfile.write(path, SAMPLE_RATE, mix(speech, noise(noise_kind, len(speech) / SAMPLE_RATE + 0.1, tmp), snr))


def write_adaptation(out: Path, recordings: Path) -> int:
    """The adaptation set: other sentences in the main set's voices and conditions, own negatives."""
    scored = set()
    for manifest in (recordings / "manifest.jsonl", recordings / "stress" / "manifest.jsonl"):
        if manifest.is_file():
            scored |= {json.loads(line)["text"] for line in manifest.read_text().splitlines() if line.strip()}
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.wav"):
        old.unlink()
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for round_ in range(ADAPTATION_ROUNDS):
            rng = random.Random(ADAPTATION_SEED + round_)
            for item in positive_sentences(rng):
                voice, speed, pitch = rng.choice(VOICES), rng.choice(SPEEDS), rng.choice(PITCHES)
                noise_spec = rng.choice(NOISES)
                if item["text"] in scored:
                    continue
                name = f"adapt_{len(rows):04d}.wav"
                spoken(item["text"], voice, speed, pitch, noise_spec, out / name, tmp)
                rows.append({"file": name, **item, "voice": voice, "speed": speed, "pitch": pitch,
                             "noise": noise_spec[0] if noise_spec else None,
                             "snr_db": noise_spec[1] if noise_spec else None, "set": "adaptation"})
        rng = random.Random(ADAPTATION_SEED - 1)
        for text in ADAPTATION_NEGATIVES:
            voice, speed, pitch = rng.choice(VOICES), rng.choice(SPEEDS), rng.choice(PITCHES)
            noise_spec = rng.choice(NOISES)
            name = f"adapt_neg_{len(rows):04d}.wav"
            spoken(text, voice, speed, pitch, noise_spec, out / name, tmp)
            rows.append({"file": name, "text": text, "subject": None, "reference": None, "relation": None,
                         "voice": voice, "speed": speed, "pitch": pitch,
                         "noise": noise_spec[0] if noise_spec else None,
                         "snr_db": noise_spec[1] if noise_spec else None, "set": "adaptation"})
        for noise_kind, level in (("whitenoise", 0.1), ("pinknoise", 0.2), ("brownnoise", 0.2), ("pinknoise", 0.05)):
            name = f"adapt_neg_{len(rows):04d}.wav"
            signal = noise(noise_kind, 3.5, tmp)[int(1.5 * SAMPLE_RATE):]  # not the main set's samples
            wavfile.write(out / name, SAMPLE_RATE, np.round(level * signal / np.max(np.abs(signal)) * 32767).astype(np.int16))
            rows.append({"file": name, "text": "", "subject": None, "reference": None, "relation": None,
                         "voice": None, "speed": None, "pitch": None, "noise": noise_kind, "snr_db": None,
                         "set": "adaptation"})
    with open(out / "manifest.jsonl", "w", encoding="utf-8") as manifest:
        for row in rows:
            manifest.write(json.dumps(row) + "\n")
    total = sum(p.stat().st_size for p in out.glob("*.wav"))
    print(f"wrote {len(rows)} adaptation recordings ({total / 1e6:.1f} MB) and manifest.jsonl to {out}")
    return 0


def write_stress(out: Path) -> int:
    """The stress subset: the regional voices, no added noise, sentences from the same generator."""
    rng = random.Random(SEED + 1)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.wav"):
        old.unlink()
    items = positive_sentences(rng)
    rng.shuffle(items)
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for i in range(N_STRESS_PER_VOICE * len(STRESS_VOICES)):
            item = items[i]
            voice = STRESS_VOICES[i % len(STRESS_VOICES)]
            speed, pitch = rng.choice(SPEEDS), rng.choice(PITCHES)
            name = f"stress_{i:03d}.wav"
            synthesize(item["text"], voice, speed, pitch, out / name, tmp)
            rows.append({"file": name, **item, "voice": voice, "speed": speed, "pitch": pitch,
                         "noise": None, "snr_db": None, "subset": "stress"})
    with open(out / "manifest.jsonl", "w", encoding="utf-8") as manifest:
        for row in rows:
            manifest.write(json.dumps(row) + "\n")
    print(f"wrote {len(rows)} stress recordings and manifest.jsonl to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
