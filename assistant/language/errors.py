"""Typed failures of the language front end: each message says what was not understood and what to say instead.

All of them derive from `NotUnderstoodError` (exit code 5) so callers can treat
"ask the person to repeat" as one case; a broken grammar file is a `GrammarError` (usage, exit 2).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence

from assistant.errors import AssistantError, UsageError


class GrammarError(UsageError):
    """The vocabulary file is missing or malformed, or a word cannot be compiled for an engine."""


class NotUnderstoodError(AssistantError):
    """The instruction could not be turned into subject, relation and reference: ask to repeat."""

    exit_code = 5


class TooLongError(NotUnderstoodError):
    """An instruction far longer than a spoken sentence (the message does not repeat it)."""

    def __init__(self, length: int, longest: int) -> None:
        super().__init__(f"the instruction is {length} characters long; please repeat it as one sentence of at "
                         f"most {longest} characters, e.g. \"place the mug to the right of the box\"")


class NoRelationError(NotUnderstoodError):
    """No relation phrase ("to the left of", "into", ...) occurs in the instruction."""

    def __init__(self, text: str, phrases: Sequence[str]) -> None:
        self.text = text
        super().__init__(
            f"no spatial relation in {text!r}; please repeat with one of: {', '.join(phrases)}"
        )


class UnknownObjectWordError(NotUnderstoodError):
    """A word stands where an object should be but is not a known object name."""

    def __init__(self, word: str, slot: str, known: dict[str, str]) -> None:
        """`known` maps every spoken object phrase (synonyms too) to its canonical name."""
        self.word = word
        self.slot = slot
        close = difflib.get_close_matches(word, list(known), n=3, cutoff=0.6)
        self.suggestions = list(dict.fromkeys(known[c] for c in close))
        hint = f" (did you mean: {', '.join(self.suggestions)}?)" if self.suggestions else ""
        super().__init__(
            f"unknown object {word!r} as the {slot}{hint}; known objects are: "
            f"{', '.join(sorted(set(known.values())))}"
        )


class MissingSlotError(NotUnderstoodError):
    """The subject (before the relation) or the reference (after it) is missing."""

    def __init__(self, slot: str, text: str, where: str) -> None:
        self.slot = slot
        super().__init__(
            f"no {slot} object {where} in {text!r}; say it like "
            f"\"put the mug to the left of the box\""
        )


class AmbiguousInstructionError(NotUnderstoodError):
    """Two relations, or two objects in one slot: the parser will not guess which one was meant."""


class SameObjectError(NotUnderstoodError):
    """Subject and reference name the same object ("put the mug on the mug")."""

    def __init__(self, name: str, text: str) -> None:
        self.name = name
        super().__init__(
            f"subject and reference are both {name!r} in {text!r}; an object cannot be placed "
            "relative to itself"
        )
