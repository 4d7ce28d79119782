"""The result of understanding one instruction: what to move, where, relative to what."""

from __future__ import annotations

from dataclasses import dataclass

from assistant.relation import Relation


@dataclass(frozen=True)
class Instruction:
    """Canonical slots of "place the <subject> <relation> the <reference>".

    `subject` and `reference` are catalog names (assistant.scene.catalog.GRAMMAR_OBJECTS);
    `text` is the transcript or typed text it was parsed from, kept for logs.
    """

    subject: str
    reference: str
    relation: Relation
    text: str

    def to_json(self) -> dict[str, str]:
        """Plain JSON fields with canonical ids (as used by `assistant parse --json`)."""
        return {
            "text": self.text,
            "subject": self.subject,
            "reference": self.reference,
            "relation": self.relation.value,
        }
