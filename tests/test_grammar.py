"""grammar/vocabulary.toml is the single source: it must agree with the enum, the catalog and the engines."""

from __future__ import annotations

import pytest

from assistant.language.errors import GrammarError
from assistant.language.grammar import (
    UNKNOWN_WORD,
    PhraseKind,
    compile_jsgf,
    compile_phrase_table,
    compile_vosk_phrases,
    load_vocabulary,
)
from assistant.relation import Relation
from assistant.scene.catalog import GRAMMAR_OBJECTS
from assistant.speech.pocketsphinx_engine import missing_pronunciations


@pytest.fixture(scope="module")
def vocabulary():
    return load_vocabulary()


def test_relation_ids_are_the_enum(vocabulary):
    """Every relation has phrases, in enum order, and no other ids exist."""
    assert list(vocabulary.relations) == list(Relation)


def test_objects_are_the_catalog(vocabulary):
    """The speakable objects are exactly the catalog's GRAMMAR_OBJECTS."""
    assert tuple(vocabulary.objects) == GRAMMAR_OBJECTS


@pytest.mark.parametrize("synonym, name", [("cup", "mug"), ("teddy", "teddy bear"), ("rubber duck", "duck")])
def test_required_synonyms(vocabulary, synonym, name):
    assert synonym in vocabulary.objects[name]


def test_every_word_has_a_pocketsphinx_pronunciation(vocabulary):
    """Fails by naming the grammar words cmudict-en-us.dict cannot pronounce."""
    assert missing_pronunciations(vocabulary) == []


def test_jsgf_compiles_in_pocketsphinx(vocabulary):
    from pocketsphinx import Decoder

    decoder = Decoder(samprate=16000, loglevel="FATAL")
    decoder.add_jsgf_string("instruction", compile_jsgf(vocabulary))  # raises on a bad grammar
    from assistant.language.context import SceneContext

    decoder.add_jsgf_string("look_alikes", compile_jsgf(vocabulary, SceneContext(referring=True)))


def test_vosk_phrases_are_the_parser_phrases(vocabulary):
    """Vosk may only hear what the parser can read, plus [unk] for everything else."""
    from assistant.language.context import SceneContext

    table = compile_phrase_table(vocabulary)
    phrases = compile_vosk_phrases(vocabulary, SceneContext(controls=True, referring=True))
    assert phrases[-1] == UNKNOWN_WORD
    assert {tuple(p.split()) for p in phrases[:-1]} == set(table.entries)
    instructions_only = compile_vosk_phrases(vocabulary)  # `run` does not listen for "undo" or "stop"
    assert set(instructions_only) == set(phrases) - set(vocabulary.control_phrases()) - set(vocabulary.referring_phrases())


def test_session_grammar_hears_control_words_on_their_own(vocabulary):
    """A session's JSGF takes "undo" / "stop" / "again" / "yes" / "no" as whole utterances, and compiles."""
    from pocketsphinx import Decoder

    from assistant.language.context import SceneContext
    from assistant.language.parser import Parser

    assert set(vocabulary.controls) == {"undo", "stop", "again", "yes", "no"}
    jsgf = compile_jsgf(vocabulary, SceneContext(controls=True))
    assert "| <control>;" in jsgf.splitlines()[2] and "<control> = undo" in jsgf
    assert "<control>" not in compile_jsgf(vocabulary)
    Decoder(samprate=16000, loglevel="FATAL").add_jsgf_string("session", jsgf)
    parser = Parser(vocabulary)
    assert [parser.control(t) for t in ("undo that", "cancel", "stop please", "once more", "yes", "no")] == \
        ["undo", "stop", "stop", "again", "yes", "no"]
    assert parser.control("put the mug on the box") is None and parser.control("undo the mug") is None


def test_phrase_table_kinds(vocabulary):
    table = compile_phrase_table(vocabulary)
    assert table.entries[("on", "top", "of")].value == "on_top"
    assert table.entries[("teddy",)].value == "teddy bear"
    assert table.entries[("can", "you")].kind is PhraseKind.FILLER
    assert table.entries[("can",)].kind is PhraseKind.OBJECT


def test_bad_relation_id_is_named(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text('verbs=["put"]\narticles=["the"]\n[fillers]\nbefore=[]\nafter=[]\n'
                    '[objects]\nmug=["mug"]\n[relations]\nbeside=["beside"]\n')
    with pytest.raises(GrammarError, match="beside"):
        load_vocabulary(path)


def test_missing_file_is_a_grammar_error(tmp_path):
    with pytest.raises(GrammarError, match="not found"):
        load_vocabulary(tmp_path / "none.toml")


def _rule(jsgf: str, name: str) -> str:
    return next(line for line in jsgf.splitlines() if line.startswith(f"<{name}> ="))


def test_a_scene_context_narrows_the_subject_and_the_reference(vocabulary):
    """Held mug (with its synonym cup), box and bowl on the table: only those object phrases remain."""
    from pocketsphinx import Decoder

    from assistant.language.context import SceneContext

    context = SceneContext.restricted(["mug"], ["box", "bowl"])
    jsgf = compile_jsgf(vocabulary, context)
    subject, reference = _rule(jsgf, "subject"), _rule(jsgf, "reference")
    assert "mug" in subject and "cup" in subject and "box" not in subject
    assert "box" in reference and "bowl" in reference and "mug" not in reference and "ball" not in reference
    assert _rule(jsgf, "relation") == _rule(compile_jsgf(vocabulary), "relation")
    Decoder(samprate=16000, loglevel="FATAL").add_jsgf_string("scene", jsgf)  # a valid grammar
    open_grammar = compile_jsgf(vocabulary)
    assert all(p in _rule(open_grammar, "subject") for p in vocabulary.object_phrases())
    assert compile_jsgf(vocabulary, SceneContext()) == open_grammar


def test_a_context_with_no_nameable_object_leaves_the_slot_open(vocabulary):
    """Only held-out (unnameable) objects on the table: the reference slot takes every object."""
    from assistant.language.context import SceneContext

    jsgf = compile_jsgf(vocabulary, SceneContext.restricted(["duck"], ["bin", "crate"]))
    assert all(p in _rule(jsgf, "reference") for p in vocabulary.object_phrases())
    assert "duck" in _rule(jsgf, "subject") and "bowl" not in _rule(jsgf, "subject")


def test_vosk_phrases_in_a_scene_drop_the_absent_objects(vocabulary):
    from assistant.language.context import SceneContext

    phrases = set(compile_vosk_phrases(vocabulary, SceneContext.restricted(["mug"], ["box"])))
    assert {"mug", "cup", "box"} <= phrases and not {"bowl", "ball", "teddy bear"} & phrases
    assert set(vocabulary.relation_phrases()) <= phrases and UNKNOWN_WORD in phrases


def test_a_scene_with_no_look_alikes_leaves_the_referring_words_out(vocabulary):
    """One object of each type: no colour, size or place words for the decoder to confuse; two mugs: they are there."""
    from dataclasses import replace

    from assistant.language.context import SceneContext

    plain = SceneContext.restricted(["ball"], ["mug", "box"])
    jsgf = compile_jsgf(vocabulary, plain)
    assert "<color>" not in jsgf and "red" not in jsgf and "next to" not in jsgf
    assert "red" not in compile_vosk_phrases(vocabulary, plain) and "red" not in compile_jsgf(vocabulary)
    looking = compile_jsgf(vocabulary, replace(plain, referring=True))
    assert "<color>" in _rule(looking, "reference") and "red" in looking
