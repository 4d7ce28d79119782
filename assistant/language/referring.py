"""Referring expressions: the words that say which object of a type is meant ("the red mug on the left").

A person names objects the way they look and where they stand: "the red mug", "the bigger box",
"the leftmost bowl", "the mug next to the plate", "the mug in the bowl". This module reads those
words into a typed `Description`; it knows nothing of the scene. What a description picks out is
decided from the camera, in `assistant.perception.referents`.

    description = describe(tokens)            # the spotted phrases of one noun phrase
    description.phrase()                       # "the red mug on the left"

Answers to a clarification question ("which mug: the red one or the blue one?") are noun
phrases too, with "one" standing for the type and ordinals picking a candidate by its place in
the question: `Parser(vocabulary).parse_answer("the first one")`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from assistant.language.errors import AmbiguousInstructionError, NotUnderstoodError
from assistant.language.grammar import ORDINAL_INDEX, PhraseKind

NEXT_TO = "next_to"
"""The neighbour relation of "next to", "beside", "near": any of the four directions holds."""


@dataclass(frozen=True)
class Landmark:
    """The object a referent is placed by: "the plate" in "the mug next to the plate"."""

    kind: str
    colors: tuple[str, ...] = ()

    def phrase(self) -> str:
        return " ".join(["the", *self.colors, self.kind])


@dataclass(frozen=True)
class Description:
    """What was said about one object beyond its type: colour terms, size, place, a neighbour.

    `kind` is the catalog type ("mug"), or None in an answer that says "the red one". `relation`
    is a `Relation` value ("inside", "left", ...) or `NEXT_TO`, with `landmark` the object it
    relates to. `ordinal` (answers only) indexes the question's candidates (0, 1, 2, or -1 for
    "the last").
    """

    kind: str | None
    colors: tuple[str, ...] = ()
    size: str | None = None
    places: tuple[str, ...] = ()
    relation: str | None = None
    landmark: Landmark | None = None
    ordinal: int | None = None

    @property
    def is_bare(self) -> bool:
        """Only the type was said ("the mug"): nothing tells one mug from another."""
        return not (self.colors or self.size or self.places or self.landmark or self.ordinal is not None)

    def phrase(self, kind: str | None = None) -> str:
        """The description in words, "the big red mug on the left" (`kind` stands in for a missing type)."""
        noun = self.kind or kind or "one"
        words = ["the"]
        if self.ordinal is not None:
            words.append({v: k for k, v in ORDINAL_INDEX.items()}.get(self.ordinal, f"number {self.ordinal + 1}"))
        words += [*([self.size] if self.size else []), *self.colors, noun]
        words += [PLACE_WORDS.get(p, p) for p in self.places]
        if self.landmark is not None and self.relation is not None:
            words += [RELATION_WORDS.get(self.relation, self.relation), self.landmark.phrase()]
        return " ".join(words)

    def to_json(self) -> dict:
        data: dict = {"kind": self.kind, "words": self.phrase()}
        if self.colors:
            data["colors"] = list(self.colors)
        if self.size:
            data["size"] = self.size
        if self.places:
            data["places"] = list(self.places)
        if self.landmark is not None:
            data["relation"] = self.relation
            data["landmark"] = {"kind": self.landmark.kind, "colors": list(self.landmark.colors)}
        if self.ordinal is not None:
            data["ordinal"] = self.ordinal
        return data


PLACE_WORDS = {"left": "on the left", "right": "on the right", "front": "in front", "back": "at the back",
               "middle": "in the middle"}
"""How a place term is said after the noun (messages and questions)."""
RELATION_WORDS = {NEXT_TO: "next to", "inside": "in", "on_top": "on", "left": "left of", "right": "right of",
                  "in_front": "in front of", "behind": "behind"}
"""How a neighbour relation is said inside a noun phrase."""


@dataclass(frozen=True)
class Spotted:
    """One spotted phrase: its kind (None: an unknown word), canonical value and words."""

    kind: PhraseKind | None
    value: str
    words: str


@dataclass
class _Builder:
    colors: list[str] = field(default_factory=list)
    size: str | None = None
    places: list[str] = field(default_factory=list)
    ordinal: int | None = None

    def take(self, token: Spotted, text: str) -> bool:
        """Record a modifier word; False when `token` is not one."""
        if token.kind is PhraseKind.COLOR:
            if token.value not in self.colors:
                self.colors.append(token.value)
        elif token.kind is PhraseKind.SIZE:
            if self.size not in (None, token.value):
                raise AmbiguousInstructionError(f"both 'big' and 'small' words in {text!r}; say one size")
            self.size = token.value
        elif token.kind is PhraseKind.PLACE:
            if token.value not in self.places:
                self.places.append(token.value)
        elif token.kind is PhraseKind.ORDINAL:
            self.ordinal = ORDINAL_INDEX[token.value]
        else:
            return False
        return True


def describe(head: Sequence[Spotted], kind: str | None, tail: Sequence[Spotted], text: str,
             answer: bool = False) -> Description:
    """The description of one noun phrase: `head` the words before its object word, `tail` those after it.

    The tail may hold place phrases ("on the left") and one neighbour: a relation or "next to"
    phrase followed by an object ("next to the plate", "in the bowl"), itself with colour words.
    Ordinals count only in answers. A second neighbour, or an object word that no relation links,
    is an AmbiguousInstructionError: the parser will not guess which object was meant.
    """
    builder = _Builder()
    for token in head:
        if token.kind is PhraseKind.ORDINAL and not answer:
            continue
        builder.take(token, text)
    relation: str | None = None
    landmark: Landmark | None = None
    landmark_colors: list[str] = []
    linked = False
    for token in tail:
        if token.kind in (PhraseKind.RELATION, PhraseKind.NEIGHBOUR):
            if linked or landmark is not None:
                raise AmbiguousInstructionError(f"more than one neighbour ({token.words!r}) in {text!r}; name the "
                                                "object by one neighbour")
            relation = token.value if token.kind is PhraseKind.RELATION else NEXT_TO
            linked = True
        elif token.kind is PhraseKind.OBJECT:
            if not linked:
                raise AmbiguousInstructionError(f"more than one object ({token.words!r}) in one slot of {text!r}; "
                                                "name one object")
            landmark, linked = Landmark(token.value, tuple(landmark_colors)), False
        elif token.kind is PhraseKind.COLOR and linked:
            landmark_colors.append(token.value)
        elif token.kind is PhraseKind.ORDINAL and not answer:
            continue
        else:
            builder.take(token, text)
    if linked:
        raise NotUnderstoodError(f"{text!r} names no object after {RELATION_WORDS.get(relation or '', '')!r}; say it "
                                 "like \"the mug next to the plate\"")
    return Description(kind, tuple(builder.colors), builder.size, tuple(builder.places), relation, landmark,
                       builder.ordinal)
