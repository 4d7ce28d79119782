"""Keyword spotting: a transcript or typed sentence -> Instruction(subject, reference, relation).

Phrases are matched longest first at each position ("on top of" before "on", "teddy bear"
before "teddy", "in front of" before "in"), so fillers, articles, punctuation and case do not
matter. The instruction must read subject, then relation, then reference; anything else is
rejected with a typed error rather than guessed.

    parser = Parser(load_vocabulary())
    parser.parse("could you put the duck into the bowl please")
    # Instruction(subject='duck', reference='bowl', relation=Relation.INSIDE, text=...)
"""

from __future__ import annotations

from dataclasses import dataclass

from assistant.language.errors import (
    AmbiguousInstructionError,
    MissingSlotError,
    NoRelationError,
    SameObjectError,
    TooLongError,
    UnknownObjectWordError,
)
from assistant.language.grammar import (
    Phrase,
    PhraseKind,
    Vocabulary,
    compile_phrase_table,
    tokenize,
)
from assistant.language.instruction import Instruction
from assistant.relation import Relation

MAX_INSTRUCTION_CHARS = 300
"""Longest instruction read: a spoken sentence is far shorter, and every message quotes it."""


@dataclass(frozen=True)
class Token:
    """A spotted phrase (or an unknown word when `phrase` is None) at token position `start`."""

    start: int
    words: str
    phrase: Phrase | None


class Parser:
    """Parses instructions with the tables compiled from one Vocabulary."""

    def __init__(self, vocabulary: Vocabulary) -> None:
        self.vocabulary = vocabulary
        self.table = compile_phrase_table(vocabulary)

    def spot(self, text: str) -> list[Token]:
        """Split text into known phrases (longest match first) and unknown single words."""
        words = tokenize(text)
        tokens: list[Token] = []
        i = 0
        while i < len(words):
            for length in range(min(self.table.longest, len(words) - i), 0, -1):
                key = words[i : i + length]
                phrase = self.table.entries.get(key)
                if phrase is not None:
                    tokens.append(Token(i, " ".join(key), phrase))
                    i += length
                    break
            else:
                tokens.append(Token(i, words[i], None))
                i += 1
        return tokens

    def parse(self, text: str) -> Instruction:
        """The instruction in `text`, or a NotUnderstoodError subclass saying what is wrong."""
        text = " ".join(text.split())
        if len(text) > MAX_INSTRUCTION_CHARS:  # the messages below quote the text
            raise TooLongError(len(text), MAX_INSTRUCTION_CHARS)
        tokens = self.spot(text)
        relations = [t for t in tokens if _kind(t) is PhraseKind.RELATION]
        if not relations:
            raise NoRelationError(text, self.vocabulary.relation_phrases())
        if len(relations) > 1:
            said = ", ".join(repr(t.words) for t in relations)
            raise AmbiguousInstructionError(
                f"more than one relation ({said}) in {text!r}; say exactly one"
            )
        split = tokens.index(relations[0])
        before, after = tokens[:split], tokens[split + 1 :]
        subject = self._slot(before, "subject", f"before {relations[0].words!r}", text, last=True)
        reference = self._slot(after, "reference", f"after {relations[0].words!r}", text, last=False)
        if subject == reference:
            raise SameObjectError(subject, text)
        return Instruction(
            subject=subject,
            reference=reference,
            relation=Relation(relations[0].phrase.value),
            text=text,
        )

    def _slot(self, tokens: list[Token], slot: str, where: str, text: str, last: bool) -> str:
        """The one object among `tokens`; an unknown word nearest the relation is blamed if none."""
        objects = [t for t in tokens if _kind(t) is PhraseKind.OBJECT]
        if len(objects) > 1:
            said = ", ".join(repr(t.words) for t in objects)
            raise AmbiguousInstructionError(
                f"more than one {slot} ({said}) {where} in {text!r}; name one object"
            )
        if objects:
            return objects[0].phrase.value
        unknown = [t for t in tokens if t.phrase is None]
        if unknown:
            word = unknown[-1] if last else unknown[0]
            known = {p: name for name, ps in self.vocabulary.objects.items() for p in ps}
            raise UnknownObjectWordError(word.words, slot, known)
        raise MissingSlotError(slot, text, where)


def _kind(token: Token) -> PhraseKind | None:
    return token.phrase.kind if token.phrase is not None else None
