"""Keyword spotting: whole Instruction objects for good input, typed errors for bad input."""

from __future__ import annotations

import pytest

from assistant.language.errors import (
    AmbiguousInstructionError,
    MissingSlotError,
    NoRelationError,
    SameObjectError,
    TooLongError,
    UnknownObjectWordError,
)
from assistant.language.grammar import load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.relation import Relation


@pytest.fixture(scope="module")
def parser():
    return Parser(load_vocabulary())


def test_a_polite_instruction_gives_subject_reference_and_relation(parser):
    """"put the duck into the bowl please": the duck, the bowl, inside; the filler word is dropped."""
    text = "put the duck into the bowl please"
    assert parser.parse(text) == Instruction("duck", "bowl", Relation.INSIDE, text)


def test_fillers_case_and_punctuation(parser):
    text = "Robot, could you PUT the Mug to the right of the box, please?"
    assert parser.parse(text) == Instruction("mug", "box", Relation.RIGHT, text)


@pytest.mark.parametrize("relation", list(Relation))
def test_every_relation_phrase(parser, relation):
    """Every phrase of every relation in grammar/ parses to that relation."""
    for phrase in parser.vocabulary.relations[relation]:
        assert parser.parse(f"place the cube {phrase} the plate").relation is relation


def test_every_object_phrase(parser):
    for name, phrases in parser.vocabulary.objects.items():
        other = "tray" if name != "tray" else "plate"
        for phrase in phrases:
            assert parser.parse(f"move the {phrase} behind the {other}").subject == name
            assert parser.parse(f"move the {other} behind the {phrase}").reference == name


@pytest.mark.parametrize("text, expected", [
    ("put the ball on top of the box", ("ball", "box", Relation.ON_TOP)),
    ("put the teddy bear on the book", ("teddy bear", "book", Relation.ON_TOP)),
    ("put the can in front of the cup", ("can", "mug", Relation.IN_FRONT)),
    ("can you put the can in back of the rubber duck for me", ("can", "duck", Relation.BEHIND)),
    ("set the ring on the left side of the apple", ("ring", "apple", Relation.LEFT)),
])
def test_longest_phrase_wins(parser, text, expected):
    i = parser.parse(text)
    assert (i.subject, i.reference, i.relation) == expected


def test_no_relation(parser):
    with pytest.raises(NoRelationError, match="to the left of"):
        parser.parse("make me a sandwich")


def test_unknown_object_suggests_nearest(parser):
    with pytest.raises(UnknownObjectWordError) as caught:
        parser.parse("put the spoon in the bowl")
    assert caught.value.word == "spoon" and caught.value.suggestions == ["sponge"]
    assert caught.value.slot == "subject"


def test_unknown_reference(parser):
    with pytest.raises(UnknownObjectWordError, match="reference"):
        parser.parse("put the mug in the sink")


def test_missing_slot_and_reversed_order(parser):
    with pytest.raises(MissingSlotError):
        parser.parse("into the bowl put the duck")
    with pytest.raises(MissingSlotError, match="reference"):
        parser.parse("put the duck into the")


def test_same_object(parser):
    with pytest.raises(SameObjectError):
        parser.parse("put the cup on the mug")


def test_two_relations_are_ambiguous(parser):
    with pytest.raises(AmbiguousInstructionError):
        parser.parse("put the mug on the plate in the box")


@pytest.mark.parametrize("text", ["place the mug left of the bóx", "place the mug left of the ｂｏｘ",
                                  "Place the MUG left of the BÓX"])
def test_accents_and_wide_letters_do_not_split_words(text):
    """Unicode is normalised before parsing: "bóx" is the box, not the unknown object "b"."""
    instruction = Parser(load_vocabulary()).parse(text)
    assert (instruction.subject, instruction.relation, instruction.reference) == ("mug", Relation.LEFT, "box")


def test_a_very_long_instruction_is_refused_in_one_short_message():
    """100 kB of text gives a message of a line, not one that quotes it (and a non-zero exit: exit 5)."""
    with pytest.raises(TooLongError) as info:
        Parser(load_vocabulary()).parse("place the mug " + "very " * 20_000 + "left of the box")
    assert len(str(info.value)) < 200 and "100029 characters" in str(info.value)
    assert info.value.exit_code == 5
