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
    NotUnderstoodError,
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
from assistant.language.referring import Description, Spotted, describe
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
        """Split text into known phrases (longest match first) and unknown single words.

        A place phrase with a preposition ("on the left") that runs into a noun phrase ("on the
        left most box", "in the middle bowl") is read as the shorter relation ("on", "in") instead:
        there the place word describes the object that follows.
        """
        words = self._compounds(tokenize(text))
        tokens: list[Token] = []
        i = 0
        while i < len(words):
            for length in range(min(self.table.longest, len(words) - i), 0, -1):
                key = words[i : i + length]
                phrase = self.table.entries.get(key)
                if phrase is not None and not self._runs_into_noun(phrase, key, words, i + length):
                    tokens.append(Token(i, " ".join(key), phrase))
                    i += length
                    break
            else:
                tokens.append(Token(i, words[i], None))
                i += 1
        return tokens

    def _runs_into_noun(self, phrase: Phrase, key: tuple[str, ...], words: tuple[str, ...], end: int) -> bool:
        """A prepositional place phrase `key` (ending at `end`) followed by "most" or an object, colour or size word."""
        if phrase.kind is not PhraseKind.PLACE or len(key) < 2 or end >= len(words):
            return False
        if words[end] == "most":
            return True
        following = next((self.table.entries[words[end:end + n]] for n in range(self.table.longest, 0, -1)
                          if words[end:end + n] in self.table.entries), None)
        return following is not None and following.kind in (PhraseKind.OBJECT, PhraseKind.COLOR, PhraseKind.SIZE)

    def _compounds(self, words: tuple[str, ...]) -> tuple[str, ...]:
        """"leftmost" read as the grammar's "left most" (the recognizer's dictionary has only the parts)."""
        out: list[str] = []
        for word in words:
            if word.endswith("most") and (word[:-4], "most") in self.table.entries:
                out += [word[:-4], "most"]
            else:
                out.append(word)
        return tuple(out)

    def control(self, text: str) -> str | None:
        """The session control term ("undo", "stop", "again", "yes", "no") when `text` is one on its own
        (fillers and articles aside: "stop please", "undo that"), else None."""
        tokens = [t for t in self.spot(text) if _kind(t) not in (PhraseKind.FILLER, PhraseKind.ARTICLE)]
        if len(tokens) == 1 and _kind(tokens[0]) is PhraseKind.CONTROL:
            return tokens[0].phrase.value
        return None

    def parse(self, text: str) -> Instruction:
        """The instruction in `text`, or a NotUnderstoodError subclass saying what is wrong.

        The relation is the first relation phrase after the subject's object word; a relation or
        "next to" phrase after the reference's object word names the reference by a neighbour
        ("put the ball into the bowl on the plate": the bowl that stands on the plate).
        """
        text = " ".join(text.split())
        if len(text) > MAX_INSTRUCTION_CHARS:  # the messages below quote the text
            raise TooLongError(len(text), MAX_INSTRUCTION_CHARS)
        tokens = self.spot(text)
        relations = [t for t in tokens if _kind(t) is PhraseKind.RELATION]
        if not relations:
            raise NoRelationError(text, self.vocabulary.relation_phrases())
        first_object = next((t for t in tokens if _kind(t) is PhraseKind.OBJECT), None)
        main = next((t for t in relations if first_object is not None and t.start > first_object.start), relations[0])
        split = tokens.index(main)
        before, after = tokens[:split], tokens[split + 1 :]
        if any(_kind(t) is PhraseKind.RELATION for t in before):
            said = ", ".join(repr(t.words) for t in relations)
            raise AmbiguousInstructionError(f"more than one relation ({said}) in {text!r}; say exactly one")
        reference_at = next((i for i, t in enumerate(after) if _kind(t) is PhraseKind.OBJECT), len(after))
        head, tail = after[:reference_at], after[reference_at + 1:]
        linked = [t for t in head if _kind(t) in (PhraseKind.RELATION, PhraseKind.NEIGHBOUR)]
        if linked:
            said = ", ".join(repr(t.words) for t in [main, *linked])
            raise AmbiguousInstructionError(f"more than one relation ({said}) in {text!r}; say exactly one")
        subject = self._slot(before, "subject", f"before {main.words!r}", text, last=True)
        reference = self._slot(after[:reference_at + 1], "reference", f"after {main.words!r}", text, last=False)
        if subject == reference:
            raise SameObjectError(subject, text)
        subject_at = max(i for i, t in enumerate(before) if _kind(t) is PhraseKind.OBJECT)
        subject_description = describe(_spotted(before[:subject_at]), subject, _spotted(before[subject_at + 1:]), text)
        reference_description = describe(_spotted(head), reference, _spotted(tail), text)
        return Instruction(
            subject=subject,
            reference=reference,
            relation=Relation(main.phrase.value),
            text=text,
            subject_description=None if subject_description.is_bare else subject_description,
            reference_description=None if reference_description.is_bare else reference_description,
        )

    def parse_answer(self, text: str) -> Description:
        """An answer to a question such as "which mug?": "the red one", "the one on the left", "the first".

        Its `kind` is the object word said, None for "one" or no noun; an answer that tells no
        object from another is a NotUnderstoodError saying how to answer.
        """
        text = " ".join(text.split())
        if len(text) > MAX_INSTRUCTION_CHARS:
            raise TooLongError(len(text), MAX_INSTRUCTION_CHARS)
        tokens = self.spot(text)
        nouns = (PhraseKind.OBJECT, PhraseKind.PLACEHOLDER)
        at = next((i for i, t in enumerate(tokens) if _kind(t) in nouns), None)
        link = next((i for i, t in enumerate(tokens) if _kind(t) in (PhraseKind.RELATION, PhraseKind.NEIGHBOUR)), None)
        if at is not None and (link is None or at < link):
            kind = tokens[at].phrase.value if _kind(tokens[at]) is PhraseKind.OBJECT else None
            head, tail = tokens[:at], tokens[at + 1:]
        else:  # no noun before the first link: "the first", "next to the plate"
            kind, cut = None, len(tokens) if link is None else link
            head, tail = tokens[:cut], tokens[cut:]
        description = describe(_spotted(head), kind, _spotted(tail), text, answer=True)
        if description.is_bare and kind is None:
            raise NotUnderstoodError(f"{text!r} does not say which one; answer like \"the red one\", \"the one on "
                                     "the left\" or \"the first\"")
        return description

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


def _spotted(tokens: list[Token]) -> list[Spotted]:
    return [Spotted(_kind(t), t.phrase.value if t.phrase is not None else t.words, t.words) for t in tokens]


def _kind(token: Token) -> PhraseKind | None:
    return token.phrase.kind if token.phrase is not None else None
