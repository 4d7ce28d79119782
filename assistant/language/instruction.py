"""The result of understanding one instruction: what to move, where, relative to what."""

from __future__ import annotations

from dataclasses import dataclass

from assistant.language.referring import Description
from assistant.relation import Relation


@dataclass(frozen=True)
class Instruction:
    """Canonical slots of "place the <subject> <relation> the <reference>".

    `subject` and `reference` are catalog names (assistant.scene.catalog.GRAMMAR_OBJECTS);
    `text` is the transcript or typed text it was parsed from, kept for logs. The descriptions
    hold what was said beyond the type ("the red mug on the left"), None when nothing was: which
    object they pick is decided from the camera (`assistant.perception.referents`).
    """

    subject: str
    reference: str
    relation: Relation
    text: str
    subject_description: Description | None = None
    reference_description: Description | None = None

    def described(self, slot: str) -> Description:
        """The description of "subject" or "reference", a bare one ("the mug") when nothing more was said."""
        given = self.subject_description if slot == "subject" else self.reference_description
        return given or Description(self.subject if slot == "subject" else self.reference)

    def to_json(self) -> dict:
        """Plain JSON fields with canonical ids (as used by `assistant parse --json`)."""
        data: dict = {
            "text": self.text,
            "subject": self.subject,
            "reference": self.reference,
            "relation": self.relation.value,
        }
        if self.subject_description is not None:
            data["subject_description"] = self.subject_description.to_json()
        if self.reference_description is not None:
            data["reference_description"] = self.reference_description.to_json()
        return data
