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


@pytest.mark.parametrize("text", ["put the mug on in the box", "put the mug on the plate in the box near the bowl",
                                  "put the ball left of the mug the box"])
def test_two_relations_or_objects_in_one_slot_are_ambiguous(parser, text):
    with pytest.raises(AmbiguousInstructionError):
        parser.parse(text)


@pytest.mark.parametrize("text, subject, reference, relation, words", [
    ("put the ball left of the red mug", "ball", "mug", Relation.LEFT, "the red mug"),
    ("place the cube on the leftmost box", "cube", "box", Relation.ON_TOP, "the box on the left"),
    ("place the cube in the middle bowl", "cube", "bowl", Relation.INSIDE, "the bowl in the middle"),
    ("put the ball into the bowl on the plate", "ball", "bowl", Relation.INSIDE, "the bowl on the plate"),
    ("put the ball in front of the mug next to the blue plate", "ball", "mug", Relation.IN_FRONT,
     "the mug next to the blue plate"),
    ("put the ball behind the smaller bowl please", "ball", "bowl", Relation.BEHIND, "the small bowl"),
    ("put the cube to the right of the big grey mug on the left", "cube", "mug", Relation.RIGHT,
     "the big grey mug on the left"),
])
def test_referring_expressions_describe_the_reference(parser, text, subject, reference, relation, words):
    """Colour, size, place and neighbour words go to the reference's description; the relation is the first after
    the subject, a later one names the reference's neighbour."""
    instruction = parser.parse(text)
    assert (instruction.subject, instruction.reference, instruction.relation) == (subject, reference, relation)
    assert instruction.reference_description.phrase() == words
    assert instruction.subject_description is None


def test_a_bare_instruction_has_no_descriptions(parser):
    instruction = parser.parse("put the red ball on the box")
    assert instruction.reference_description is None
    assert instruction.subject_description.colors == ("red",)
    assert instruction.described("reference").is_bare


@pytest.mark.parametrize("text, kind, words", [
    ("the red one", None, "the red one"), ("the one on the left", None, "the one on the left"),
    ("the first", None, "the first one"), ("the left one", None, "the one on the left"),
    ("the bigger mug", "mug", "the big mug"), ("the one next to the plate", None, "the one next to the plate"),
    ("next to the plate", None, "the one next to the plate"), ("the last one please", None, "the last one"),
])
def test_answers_to_which_one(parser, text, kind, words):
    answer = parser.parse_answer(text)
    assert answer.kind == kind and answer.phrase() == words


def test_an_answer_that_tells_nothing_apart_says_how_to_answer(parser):
    from assistant.language.errors import NotUnderstoodError

    with pytest.raises(NotUnderstoodError, match="the red one"):
        parser.parse_answer("that one")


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
