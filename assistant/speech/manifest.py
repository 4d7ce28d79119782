"""The recordings manifest (recordings/manifest.jsonl): what each file says and how it was made."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from assistant.language.grammar import default_grammar_dir
from assistant.language.instruction import Instruction
from assistant.relation import Relation
from assistant.speech.errors import AudioInputError


def default_recordings_dir() -> Path:
    """recordings/ beside grammar/ in this repository."""
    return default_grammar_dir().parent / "recordings"


@dataclass(frozen=True)
class Recording:
    """One manifest row; `expected` is None for negatives (which must be rejected)."""

    path: Path
    text: str
    expected: Instruction | None
    voice: str | None
    noise: str | None
    snr_db: float | None
    subset: str | None = None
    """The manifest's "set" (e.g. "near_miss": negatives added after the original ones)."""
    family: str | None = None
    """The synthesizer family (recordings/voices/: espeak, festival-ked, festival-slt; "human")."""


def load_manifest(directory: Path | str | None = None) -> list[Recording]:
    directory = Path(directory) if directory is not None else default_recordings_dir()
    path = directory / "manifest.jsonl"
    if not path.is_file():
        raise AudioInputError(
            f"no manifest at {path}; regenerate the recordings with: python scripts/make_recordings.py"
        )
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            expected = None
            if row.get("relation"):
                expected = Instruction(
                    row["subject"], row["reference"], Relation.parse(row["relation"]), row["text"]
                )
            rows.append(Recording(directory / row["file"], row.get("text", ""), expected,
                                  row.get("voice"), row.get("noise"), row.get("snr_db"), row.get("set"),
                                  row.get("family")))
        except (KeyError, ValueError, TypeError) as error:
            raise AudioInputError(f"{path}:{number}: malformed manifest row ({error})") from None
    return rows
