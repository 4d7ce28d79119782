"""The six spatial relations: one enum that fixes ids, heatmap channel order and test lists."""

from __future__ import annotations

from enum import Enum


class Relation(str, Enum):
    """Canonical relation ids. The member order is the heatmap channel order everywhere."""

    INSIDE = "inside"
    LEFT = "left"
    RIGHT = "right"
    IN_FRONT = "in_front"
    BEHIND = "behind"
    ON_TOP = "on_top"

    @property
    def channel(self) -> int:
        """Index of this relation's map in a [6, H, W] heatmap stack."""
        return list(Relation).index(self)

    @property
    def phrase(self) -> str:
        """How to say it in an instruction ("to the left of"); the grammar accepts every one of these."""
        return _PHRASES[self]

    @classmethod
    def parse(cls, value: str) -> "Relation":
        """Look a relation up by its canonical id, with a message listing the valid ones."""
        try:
            return cls(value)
        except ValueError:
            known = ", ".join(r.value for r in cls)
            raise ValueError(f"unknown relation {value!r}: known relations are {known}") from None

    def __str__(self) -> str:  # JSON and logs show the id, not "Relation.LEFT"
        return self.value


_PHRASES = {
    Relation.INSIDE: "inside",
    Relation.LEFT: "to the left of",
    Relation.RIGHT: "to the right of",
    Relation.IN_FRONT: "in front of",
    Relation.BEHIND: "behind",
    Relation.ON_TOP: "on top of",
}

DIRECTIONAL = (Relation.LEFT, Relation.RIGHT, Relation.IN_FRONT, Relation.BEHIND)
"""Relations defined by a direction in the viewer's table frame (as opposed to support/containment)."""
