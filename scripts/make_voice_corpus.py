#!/usr/bin/env python3
"""Regenerate the multi-family voice corpus (recordings/voices/) that held-out-family evaluation reads.

Why several synthesizer families: settings tuned and a model adapted on one synthesizer fit that
synthesizer, not speech. `assistant bench asr --hold-out FAMILY` tunes on all families but one and
reports the one left out, so every figure it gives is on voices nothing was fitted to. Families:

- `espeak`: espeak-ng, the main set's 12 US/British voices and variants, 4 speeds, 3 pitches;
- `festival-ked`: festival's diphone voice ked (package festvox-kdlpc16k), American male;
- `festival-slt`: festival's HTS voice slt (package festvox-us-slt-hts), American female,
  statistical-parametric, much closer to natural speech than either diphone synthesizer.

Flite is kept out entirely: it is held out for acceptance. Festival voices get variants by sox
(tempo 0.85-1.15, pitch -200..+200 cents). Every family says sentences from the same generator as
recordings/ (`assistant.speech.prompts`), the same off-topic and near-miss negatives, under the
same noises and SNRs, and then goes through a far-field channel: room reverberation (sox
`reverb`), a level change of the microphone's distance (-20..+6 dB) and, for some files, the
clipping of an overdriven preamplifier. The manifest records each file's family, voice and channel.

    apt-get install -y espeak-ng sox festival festvox-kdlpc16k festvox-us-slt-hts
    python scripts/make_voice_corpus.py                   # recordings/voices/ (not committed)
    python scripts/make_voice_corpus.py --regression      # recordings/voices_regression/ (committed, small)
    python scripts/make_voice_corpus.py --adaptation      # recordings/voices_adaptation/ (not committed)

The adaptation set is for adapting the acoustic model on a mix of families and testing it on the
family left out (`assistant train asr --families ...`, then `bench asr --hold-out`): other sentences
than the scored sets (none equal to one of recordings/voices/, voices_regression/ or recordings/),
its own negatives, the same voices, noises and channel.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_recordings import (  # noqa: E402
    ADAPTATION_NEGATIVES, NEAR_MISS, NOISES, OFF_TOPIC, PITCHES, SPEEDS, VOICES, mix, noise,
)

from assistant.language import load_vocabulary  # noqa: E402
from assistant.speech import synthesis  # noqa: E402
from assistant.speech.prompts import instruction_sentences  # noqa: E402

SEED = 20261217
SAMPLE_RATE = 16000
FAMILIES = synthesis.FAMILIES
FESTIVAL_TEMPOS = (0.85, 1.0, 1.15)
FESTIVAL_PITCH_CENTS = (-200, 0, 0, 200)
# The far-field channel: (reverberance %, level dB, clipped). A third of files have none.
CHANNELS = (
    (None, 0, False), (None, 0, False), (None, 0, False),
    (40, 0, False), (70, -6, False), (None, -20, False),
    (50, -12, False), (None, 6, True), (30, 0, True),
)
POSITIVES = {"full": 40, "regression": 10, "adaptation": 400}
NEGATIVES = {"full": None, "regression": 6, "adaptation": None}  # None: every sentence of its negatives
SCORED_SETS = ("voices", "voices_regression", ".")
"""recordings/ folders whose sentences an adaptation set must not say."""


def run(*cmd: str) -> None:
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def synthesize(family: str, text: str, rng: random.Random, tmp: Path) -> tuple[np.ndarray, str]:
    """One utterance of `family` in a voice drawn from `rng`: (int16 16 kHz samples, voice label)."""
    out = tmp / "speech.wav"
    if family == "espeak":
        voice, speed, pitch = rng.choice(VOICES), rng.choice(SPEEDS), rng.choice(PITCHES)
        synthesis.espeak(text, voice, speed, pitch, out)
        label = f"{voice} s{speed} p{pitch}"
    else:
        tempo, cents = rng.choice(FESTIVAL_TEMPOS), rng.choice(FESTIVAL_PITCH_CENTS)
        synthesis.festival(text, family, tempo, cents, out)
        label = f"{synthesis.FESTIVAL_VOICES[family]} t{tempo:g} p{cents:+d}"
    return wavfile.read(out)[1], label


def far_field(samples: np.ndarray, reverb: int | None, level_db: float, clipped: bool, tmp: Path) -> np.ndarray:
    """Room reverberation (sox reverb, the tail cut 0.3 s after the speech), clipping, level change."""
    x = samples
    if reverb is not None:
        src, out = tmp / "dry.wav", tmp / "wet.wav"
        wavfile.write(src, SAMPLE_RATE, x)
        run("sox", "-R", str(src), str(out), "gain", "-6", "reverb", str(reverb), "50", "80", "trim", "0",
            f"{len(x) / SAMPLE_RATE + 0.3:.3f}")
        x = wavfile.read(out)[1]
    y = x.astype(np.float64) / 32768.0
    if clipped:  # an overdriven input stage: 12 dB too hot, flattened at full scale
        y = np.clip(y / max(np.max(np.abs(y)), 1e-9) * 0.5 * 10 ** (12 / 20), -1.0, 1.0)
    y = y * 10 ** (level_db / 20)
    return np.round(np.clip(y, -1.0, 32767 / 32768) * 32768).astype(np.int16)


def utterance(family: str, text: str, rng: random.Random, tmp: Path) -> tuple[np.ndarray, dict]:
    """Synthesize, mix in noise at the main set's SNRs, pass through a far-field channel."""
    speech, voice = synthesize(family, text, rng, tmp)
    noise_spec = rng.choice(NOISES)
    if noise_spec is not None:
        speech = mix(speech, noise(noise_spec[0], len(speech) / SAMPLE_RATE + 0.1, tmp), noise_spec[1])
    reverb, level_db, clipped = rng.choice(CHANNELS)
    samples = far_field(speech, reverb, level_db, clipped, tmp)
    return samples, {"family": family, "voice": voice,
                     "noise": noise_spec[0] if noise_spec else None, "snr_db": noise_spec[1] if noise_spec else None,
                     "reverb": reverb, "level_db": level_db, "clipped": clipped}


def scored_sentences(recordings: Path) -> set[str]:
    """Every sentence said in the scored sets (recordings/, its voices/ and voices_regression/)."""
    texts = set()
    for folder in SCORED_SETS:
        manifest = recordings / folder / "manifest.jsonl"
        if manifest.is_file():
            texts |= {json.loads(line)["text"] for line in manifest.read_text().splitlines() if line.strip()}
    return texts


def sentences(size: str, family: str, recordings: Path) -> list[dict]:
    """The instructions a family says: shared by the families in the scored sets; for adaptation, a
    family's own draw, with every sentence of a scored set left out."""
    if size != "adaptation":
        return instruction_sentences(load_vocabulary(), POSITIVES[size], random.Random(f"{SEED}-{size}"))
    scored = scored_sentences(recordings)
    drawn = instruction_sentences(load_vocabulary(), 2 * POSITIVES[size], random.Random(f"{SEED}-{size}-{family}"))
    return [item for item in drawn if item["text"] not in scored][:POSITIVES[size]]


def write_family(family: str, out: Path, size: str, tmp: Path, recordings: Path) -> list[dict]:
    """The family's instructions and negatives; file names are prefixed with the family."""
    rng = random.Random(f"{SEED}-{family}-{size}")
    items = sentences(size, family, recordings)
    if size == "adaptation":
        negatives = [(t, "adaptation") for t in ADAPTATION_NEGATIVES]
    else:
        negatives = [(t, "original") for t in OFF_TOPIC] + [(t, "near_miss") for t in NEAR_MISS]
    if NEGATIVES[size] is not None:
        negatives = random.Random(SEED).sample(negatives, NEGATIVES[size])
    rows = []
    for i, item in enumerate(items):
        name = f"{family}_pos_{i:03d}.wav"
        samples, info = utterance(family, item["text"], rng, tmp)
        wavfile.write(out / name, SAMPLE_RATE, samples)
        rows.append({"file": name, **item, **info})
    for j, (text, subset) in enumerate(negatives):
        name = f"{family}_neg_{j:03d}.wav"
        samples, info = utterance(family, text, rng, tmp)
        wavfile.write(out / name, SAMPLE_RATE, samples)
        rows.append({"file": name, "text": text, "subject": None, "reference": None, "relation": None,
                     **info, "set": subset})
    if size != "regression":  # noise alone, through the same channel (no family voice: the family's own draw)
        for k, (kind, level) in enumerate((("pinknoise", 0.1), ("brownnoise", 0.3))):
            name = f"{family}_neg_noise_{k}.wav"
            skip = 1.5 if size == "adaptation" else 0.5  # an adaptation set's noise: other samples
            signal = noise(kind, 2.5 + k + skip - 0.5, tmp)[int(skip * SAMPLE_RATE):]
            reverb, level_db, clipped = rng.choice(CHANNELS)
            samples = far_field(np.round(level * signal / np.max(np.abs(signal)) * 32767).astype(np.int16),
                                reverb, level_db, clipped, tmp)
            wavfile.write(out / name, SAMPLE_RATE, samples)
            rows.append({"file": name, "text": "", "subject": None, "reference": None, "relation": None,
                         "family": family, "voice": None, "noise": kind, "snr_db": None, "reverb": reverb,
                         "level_db": level_db, "clipped": clipped,
                         "set": "adaptation" if size == "adaptation" else "original"})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default recordings/voices/, or recordings/voices_regression/)")
    parser.add_argument("--regression", action="store_true",
                        help=f"the small committed regression set: {POSITIVES['regression']} instructions and "
                             f"{NEGATIVES['regression']} negatives per family")
    parser.add_argument("--adaptation", action="store_true",
                        help=f"an adaptation set: {POSITIVES['adaptation']} other instructions and "
                             f"{len(ADAPTATION_NEGATIVES)} other negatives per family (recordings/voices_adaptation/)")
    parser.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    args = parser.parse_args(argv)
    if args.regression and args.adaptation:
        parser.error("--regression and --adaptation are two different sets: give one")
    size = "regression" if args.regression else "adaptation" if args.adaptation else "full"
    recordings = Path(__file__).resolve().parents[1] / "recordings"
    out = args.out or recordings / {"full": "voices", "regression": "voices_regression",
                                    "adaptation": "voices_adaptation"}[size]
    needed = {"espeak-ng": "espeak-ng", "sox": "sox", "text2wave": "festival festvox-kdlpc16k festvox-us-slt-hts"}
    for tool, package in needed.items():
        if shutil.which(tool) is None:
            print(f"error: {tool} not found; run: apt-get install -y {package}", file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        for family in args.families:
            for old in out.glob(f"{family}_*.wav"):
                old.unlink()
            rows += write_family(family, out, size, Path(tmp_name), recordings)
            print(f"{family}: {sum(r['family'] == family for r in rows)} files", file=sys.stderr)
    manifest = out / "manifest.jsonl"
    kept = []
    if manifest.is_file():  # rows of families not regenerated now stay
        kept = [line for line in manifest.read_text().splitlines()
                if line.strip() and json.loads(line).get("family") not in args.families]
    with open(manifest, "w", encoding="utf-8") as f:
        for line in kept:
            f.write(line + "\n")
        for row in rows:
            f.write(json.dumps(row) + "\n")
    total = sum(p.stat().st_size for p in out.glob("*.wav"))
    print(f"wrote {len(rows)} recordings ({total / 1e6:.1f} MB) and {manifest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
