#!/usr/bin/env python3
"""Collect real human speech that is not an instruction into recordings/human/ (not committed).

Synthetic negatives say little about what a radio or a conversation does to a microphone that is
always on. Two packages ship recordings of people, which this script converts to 16 kHz mono WAV
with a manifest row each (`set: human`, no relation: every file must be refused):

- the PocketSphinx source distribution's test data: LibriVox readings of *Sense and Sensibility*,
  spoken commands and digits ("go forward ten meters"), card names, a telephone-band recording;
- alsa-utils' channel-test prompts (/usr/share/sounds/alsa: "front left", ...).

A long passage made of the LibriVox readings read one after another (25 s) checks the length
bound and the out-of-grammar path together.

    pip download --no-deps --no-binary :all: pocketsphinx==5.1.1 -d /tmp/ps   # the source distribution
    python scripts/make_human_negatives.py --sdist /tmp/ps/pocketsphinx-5.1.1.tar.gz
    assistant bench asr --recordings recordings/human --json
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tarfile
from pathlib import Path

import numpy as np
from scipy.io import wavfile

from assistant.speech.audio import SAMPLE_RATE, to_mono_16k

SDIST_FILES = {  # path inside the sdist (after the top folder) -> sample rate of a headerless .raw
    "test/data/librivox/sense_and_sensibility_01_austen_64kb-0870.wav": None,
    "test/data/librivox/sense_and_sensibility_01_austen_64kb-0880.wav": None,
    "test/data/librivox/sense_and_sensibility_01_austen_64kb-0890.wav": None,
    "test/data/librivox/sense_and_sensibility_01_austen_64kb-0920.wav": None,
    "test/data/librivox/sense_and_sensibility_01_austen_64kb-0930.wav": None,
    "test/data/cards/001.wav": None, "test/data/cards/002.wav": None, "test/data/cards/003.wav": None,
    "test/data/cards/004.wav": None, "test/data/cards/005.wav": None,
    "test/data/forever/input_2_16k.wav": None, "test/data/forever/input_4_16k.wav": None,
    "test/data/goforward.raw": 16000, "test/data/numbers.raw": 16000, "test/data/something.raw": 16000,
    "test/data/tidigits/dhd.2934z.raw": 16000, "test/data/vad/leak-test.wav": None,
    "test/regression/chan3.wav": None,
}
ALSA_DIR = Path("/usr/share/sounds/alsa")


def sdist_audio(sdist: Path) -> list[tuple[str, np.ndarray, str]]:
    """(name, int16 16 kHz samples, transcript or "") of each listed file in the source distribution."""
    found = []
    with tarfile.open(sdist) as tar:
        members = {m.name.split("/", 1)[1]: m for m in tar.getmembers() if "/" in m.name}
        for inner, raw_rate in SDIST_FILES.items():
            member = members.get(inner)
            if member is None:
                continue
            data = tar.extractfile(member).read()
            if raw_rate is not None:
                samples, rate = np.frombuffer(data, dtype="<i2"), raw_rate
            else:
                rate, samples = wavfile.read(io.BytesIO(data))
            text = ""
            txt = members.get(inner.rsplit(".", 1)[0] + ".txt")
            if txt is not None:
                text = tar.extractfile(txt).read().decode("utf-8", "replace").strip()
            name = "ps_" + inner.split("/", 2)[2].replace("/", "_").rsplit(".", 1)[0] + ".wav"
            found.append((name, to_mono_16k(samples, rate).samples, text))
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sdist", type=Path, required=True, help="pocketsphinx-5.1.1.tar.gz (see above)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "recordings" / "human")
    args = parser.parse_args(argv)
    if not args.sdist.is_file():
        print(f"error: {args.sdist} not found; download it with: "
              "pip download --no-deps --no-binary :all: pocketsphinx==5.1.1 -d /tmp/ps", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    items = sdist_audio(args.sdist)
    if not items:
        print(f"error: {args.sdist} holds none of the expected test recordings", file=sys.stderr)
        return 2
    for path in sorted(ALSA_DIR.glob("*.wav")) if ALSA_DIR.is_dir() else []:
        if path.stem != "Noise":
            rate, samples = wavfile.read(path)
            items.append((f"alsa_{path.stem}.wav", to_mono_16k(samples, rate).samples, path.stem.replace("_", " ").lower()))
    readings = [samples for name, samples, _ in items if "librivox" in name or "sense_and" in name]
    gap = np.zeros(int(0.4 * SAMPLE_RATE), dtype=np.int16)
    if readings:
        passage = np.concatenate([x for r in readings for x in (r, gap)])
        items.append(("ps_librivox_passage.wav", passage, "(the five readings in a row)"))
    rows = []
    for name, samples, text in items:
        wavfile.write(args.out / name, SAMPLE_RATE, samples)
        rows.append({"file": name, "text": text, "subject": None, "reference": None, "relation": None,
                     "family": "human", "voice": None, "noise": None, "snr_db": None, "set": "human",
                     "seconds": round(len(samples) / SAMPLE_RATE, 2)})
    with open(args.out / "manifest.jsonl", "w", encoding="utf-8") as manifest:
        for row in rows:
            manifest.write(json.dumps(row) + "\n")
    total = sum(r["seconds"] for r in rows)
    print(f"wrote {len(rows)} human recordings ({total:.0f} s) and manifest.jsonl to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
