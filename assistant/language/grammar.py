"""Load grammar/vocabulary.toml and compile it for every consumer (JSGF, Vosk, the parser).

One source, several compiled forms (the rhasspy-nlu / wyoming-vosk pattern): the decoder can only
hear what the parser can read, and a test checks that they agree.

    vocabulary = load_vocabulary()
    jsgf = compile_jsgf(vocabulary)          # PocketSphinx
    phrases = compile_vosk_phrases(vocabulary)  # Vosk KaldiRecognizer grammar
    table = compile_phrase_table(vocabulary)    # parser keyword tables
"""

from __future__ import annotations

import re
import tomllib
import unicodedata
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from assistant.language.context import SceneContext
from assistant.language.errors import GrammarError
from assistant.relation import Relation

VOCABULARY_FILE = "vocabulary.toml"
_TOKEN = re.compile(r"[a-z']+")


def default_grammar_dir() -> Path:
    """The repository's grammar/ folder (the package is installed editable from the repo)."""
    return Path(__file__).resolve().parents[2] / "grammar"


def tokenize(text: str) -> tuple[str, ...]:
    """Lower-case word tokens; punctuation and digits separate words and are dropped.

    Unicode is normalised first (NFKD, combining accents dropped): "bóx" is "box" and a
    full-width "ｂｏｘ" too, instead of an accented letter splitting the word ("b", "x").
    """
    text = "".join(c for c in unicodedata.normalize("NFKD", text) if not unicodedata.combining(c))
    return tuple(_TOKEN.findall(text.lower().replace("-", " ")))


@dataclass(frozen=True)
class Vocabulary:
    """Everything a person may say, as typed data (phrases are normalised token strings).

    objects: canonical catalog name -> spoken phrases (the name itself first, then synonyms).
    relations: relation -> spoken phrases.
    """

    objects: dict[str, tuple[str, ...]]
    relations: dict[Relation, tuple[str, ...]]
    verbs: tuple[str, ...]
    articles: tuple[str, ...]
    fillers_before: tuple[tuple[str, ...], ...]  # optional slots before the verb, in order
    fillers_after: tuple[tuple[str, ...], ...]  # optional slots after the reference, in order
    colors: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Basic colour term -> spoken words ("the red mug")."""
    sizes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """"big" / "small" -> spoken words ("the bigger box")."""
    places: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """left, right, front, back, middle -> spoken phrases ("the mug on the left", "the leftmost mug")."""
    neighbours: tuple[str, ...] = ()
    """Phrases naming a referent by an object beside it ("the mug next to the plate")."""
    ordinals: tuple[str, ...] = ()
    """Answer words that pick a candidate by its place in the question ("the first")."""
    placeholders: tuple[str, ...] = ()
    """The word standing for the object type in an answer ("the red one")."""
    controls: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Session control term (undo, stop, again, yes, no) -> spoken phrases; each is a whole utterance."""

    def control_phrases(self) -> tuple[str, ...]:
        return tuple(p for phrases in self.controls.values() for p in phrases)

    def referring_phrases(self) -> tuple[str, ...]:
        """Every word and phrase that tells objects of one type apart, answers included."""
        groups = (*self.colors.values(), *self.sizes.values(), *self.places.values())
        return tuple(p for g in groups for p in g) + self.neighbours + self.ordinals + self.placeholders

    @property
    def fillers(self) -> tuple[str, ...]:
        """Every filler phrase, wherever it may stand (the parser ignores them anywhere)."""
        slots = self.fillers_before + self.fillers_after
        return tuple(dict.fromkeys(p for slot in slots for p in slot))

    def object_phrases(self) -> tuple[str, ...]:
        return tuple(p for phrases in self.objects.values() for p in phrases)

    def relation_phrases(self) -> tuple[str, ...]:
        return tuple(p for phrases in self.relations.values() for p in phrases)

    def phrases(self) -> tuple[str, ...]:
        """Every phrase of every kind, in file order."""
        return (
            self.verbs + self.articles + self.fillers + self.object_phrases()
            + self.relation_phrases() + self.referring_phrases() + self.control_phrases()
        )

    def words(self) -> tuple[str, ...]:
        """Sorted distinct words: what a recognizer's dictionary must pronounce."""
        return tuple(sorted({w for p in self.phrases() for w in p.split()}))


def load_vocabulary(path: Path | str | None = None) -> Vocabulary:
    """Read and validate a vocabulary file (default: grammar/vocabulary.toml of this repo)."""
    path = Path(path) if path is not None else default_grammar_dir() / VOCABULARY_FILE
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GrammarError(f"vocabulary file not found: {path}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise GrammarError(f"cannot read vocabulary file {path}: {error}") from None

    def phrase_list(value: object, where: str) -> tuple[str, ...]:
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise GrammarError(f"{path}: {where} must be a non-empty list of strings")
        phrases = tuple(" ".join(tokenize(v)) for v in value)
        if any(not p for p in phrases):
            raise GrammarError(f"{path}: {where} contains an empty phrase")
        return phrases

    def table(key: str) -> dict:
        value = data.get(key)
        if not isinstance(value, dict) or not value:
            raise GrammarError(f"{path}: missing table [{key}]")
        return value

    relations: dict[Relation, tuple[str, ...]] = {}
    for key, value in table("relations").items():
        try:
            relation = Relation.parse(key)
        except ValueError as error:
            raise GrammarError(f"{path}: [relations] {error}") from None
        relations[relation] = phrase_list(value, f"relations.{key}")
    objects = {
        " ".join(tokenize(name)): phrase_list(value, f"objects.{name!r}")
        for name, value in table("objects").items()
    }
    fillers = data.get("fillers")
    if not isinstance(fillers, dict):
        raise GrammarError(f"{path}: missing table [fillers] with lists 'before' and 'after'")

    def slots(key: str) -> tuple[tuple[str, ...], ...]:
        value = fillers.get(key, [])
        if not isinstance(value, list):
            raise GrammarError(f"{path}: fillers.{key} must be a list of phrase lists")
        return tuple(phrase_list(v, f"fillers.{key}[{i}]") for i, v in enumerate(value))

    def optional_table(key: str, allowed: tuple[str, ...] | None = None) -> dict[str, tuple[str, ...]]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            raise GrammarError(f"{path}: [{key}] must be a table of phrase lists")
        if allowed is not None and set(value) - set(allowed):
            raise GrammarError(f"{path}: [{key}] has {', '.join(sorted(set(value) - set(allowed)))}; "
                               f"allowed: {', '.join(allowed)}")
        return {name: phrase_list(v, f"{key}.{name}") for name, v in value.items()}

    neighbours = optional_table("neighbours")
    answers = optional_table("answers", ("ordinals", "placeholder"))
    return Vocabulary(
        objects=objects,
        relations=relations,
        verbs=phrase_list(data.get("verbs"), "verbs"),
        articles=phrase_list(data.get("articles"), "articles"),
        fillers_before=slots("before"),
        fillers_after=slots("after"),
        colors=optional_table("colors"),
        sizes=optional_table("sizes", SIZE_TERMS),
        places=optional_table("places", PLACE_TERMS),
        neighbours=tuple(p for phrases in neighbours.values() for p in phrases),
        ordinals=answers.get("ordinals", ()),
        placeholders=answers.get("placeholder", ()),
        controls=optional_table("control", CONTROL_TERMS),
    )


CONTROL_TERMS = ("undo", "stop", "again", "yes", "no")
"""The session control terms (`assistant.session`)."""
ANSWER_TERMS = ("yes", "no", "stop")
"""The control terms that answer a yes/no question (`SceneContext.answers`)."""
SIZE_TERMS = ("big", "small")
"""The size terms the resolver knows (`assistant.perception.referents`)."""
PLACE_TERMS = ("left", "right", "front", "back", "middle")
"""The place terms the resolver knows."""
ORDINAL_INDEX = {"first": 0, "second": 1, "third": 2, "fourth": 3, "fifth": 4, "last": -1}
"""Candidate index an ordinal answer picks (the ordinals of the vocabulary's [answers] table)."""
_PREPOSITIONS = ("in", "on", "at")


def _before_noun(phrase: str) -> bool:
    """A place phrase that stands before the object word ("the left mug"), not after it ("the mug on the left")."""
    return phrase.split()[0] not in _PREPOSITIONS


# --- JSGF for PocketSphinx -----------------------------------------------------------------


def answer_phrases(vocabulary: Vocabulary) -> tuple[str, ...]:
    """The phrases that answer a yes/no question ("yes", "no", "stop", "cancel")."""
    return tuple(p for term in ANSWER_TERMS for p in vocabulary.controls.get(term, ()))


def compile_jsgf(vocabulary: Vocabulary, context: SceneContext | None = None) -> str:
    """A JSGF grammar in the fixed order fillers, verb, subject, relation, reference, fillers.

    The fixed order narrows every decision: an object word is only ever compared with other
    object words, a relation phrase with relation phrases, and fillers sit in optional slots
    rather than a free loop that could soak up noise. A `context` narrows the subject and the
    reference to the objects of the scene (`assistant.language.context`), and asks for the words
    that tell look-alikes apart ("the red mug") where the scene has some (`SceneContext.referring`).
    """

    def alternatives(phrases: tuple[str, ...]) -> str:
        return " | ".join(phrases)

    if context is not None and context.answers:
        return f"#JSGF V1.0;\ngrammar instruction;\npublic <instruction> = {alternatives(answer_phrases(vocabulary))};\n"
    subjects, references = object_phrases_in(vocabulary, context)
    before = " ".join(f"[{alternatives(slot)}]" for slot in vocabulary.fillers_before)
    after = " ".join(f"[{alternatives(slot)}]" for slot in vocabulary.fillers_after)
    body = " ".join(x for x in (before, "<verb> <subject> <relation> <reference>", after) if x)
    articles = f"[{alternatives(vocabulary.articles)}]"

    relation_rules = [
        f"<{relation.value}> = {alternatives(phrases)};"
        for relation, phrases in vocabulary.relations.items()
    ]
    referring, modifiers_rules = {"subject": "", "before": "", "after": ""}, []
    if context is not None and context.referring:
        referring, modifiers_rules = _referring_rules(vocabulary, articles, references)
    controls = vocabulary.control_phrases() if context is not None and context.controls else ()
    if controls:  # a session also listens for "undo", "stop", "again", "yes", "no" on their own
        body = f"({body}) | <control>"
    lines = [
        "#JSGF V1.0;",
        "grammar instruction;",
        f"public <instruction> = {body};",
        *([f"<control> = {alternatives(controls)};"] if controls else []),
        f"<verb> = {alternatives(vocabulary.verbs)};",
        f"<subject> = {articles} {referring['subject']}({alternatives(subjects)});",
        f"<reference> = {articles} {referring['before']}({alternatives(references)}){referring['after']};",
        "<relation> = " + " | ".join(f"<{r.value}>" for r in vocabulary.relations) + ";",
        *relation_rules,
        *modifiers_rules,
    ]
    return "\n".join(lines) + "\n"


def require_wake(jsgf: str, wake: str | None) -> str:
    """`jsgf` with its optional first address slot made obligatory: the instruction must start with `wake`
    (None: unchanged). A wake phrase that is not that slot's word is a GrammarError."""
    if wake is None:
        return jsgf
    slot = f"public <instruction> = [{wake}]"
    if slot not in jsgf:
        raise GrammarError(
            f"wake phrase {wake!r} is not the first optional address slot of grammar/vocabulary.toml "
            f"([fillers] before = [[{wake!r}], ...]); use one that is")
    return jsgf.replace(slot, f"public <instruction> = {wake}", 1)


def _referring_rules(vocabulary: Vocabulary, articles: str, references: tuple[str, ...]) -> tuple[dict[str, str], list[str]]:
    """The optional words that tell objects apart, as rule references for the subject and the reference, and
    their rules: size and colour before a subject; place, size and colour before a reference and a place or
    a neighbour after it ("the big red mug", "the mug on the left", "the mug next to the plate"). Kept to
    one optional word per slot so that the grammar stays small for the decoder."""
    slots = {"subject": "", "before": "", "after": ""}
    rules: list[str] = []
    colors = tuple(p for phrases in vocabulary.colors.values() for p in phrases)
    sizes = tuple(p for phrases in vocabulary.sizes.values() for p in phrases)
    places = tuple(p for phrases in vocabulary.places.values() for p in phrases)
    before_places = tuple(p for p in places if _before_noun(p))
    after_places = tuple(p for p in places if not _before_noun(p))
    if sizes:
        rules.append(f"<size> = {' | '.join(sizes)};")
        slots["subject"] += "[<size>] "
    if colors:
        rules.append(f"<color> = {' | '.join(colors)};")
        slots["subject"] += "[<color>] "
    if before_places:
        rules.append(f"<place_word> = {' | '.join(before_places)};")
        slots["before"] += "[<place_word>] "
    slots["before"] += slots["subject"]
    locative = []
    if after_places:
        rules.append(f"<place_phrase> = {' | '.join(after_places)};")
        locative.append("<place_phrase>")
    link = ["<relation>"] + (["<neighbour>"] if vocabulary.neighbours else [])
    if vocabulary.neighbours:
        rules.append(f"<neighbour> = {' | '.join(vocabulary.neighbours)};")
    if colors or sizes or places or vocabulary.neighbours:
        color = "[<color>] " if colors else ""
        rules.append(f"<landmark> = {articles} {color}({' | '.join(references)});")
        locative.append(f"({' | '.join(link)}) <landmark>")
        rules.append(f"<locative> = {' | '.join(locative)};")
        slots["after"] = " [<locative>]"
    return slots, rules


def compile_answer_jsgf(vocabulary: Vocabulary, context: SceneContext | None = None) -> str:
    """A JSGF grammar for the answer to a clarification question ("which mug?"): "the red one", "the one on
    the left", "the first", "the big mug", or a whole new reference. `context` narrows the object words to
    the scene's references, as for instructions."""
    articles = f"[{' | '.join(vocabulary.articles)}]"
    _, references = object_phrases_in(vocabulary, context)
    slots, rules = _referring_rules(vocabulary, articles, references)
    noun = " | ".join(vocabulary.placeholders + references)
    ordinal = f" | {articles} <ordinal> [{' | '.join(vocabulary.placeholders)}]" if vocabulary.ordinals and \
        vocabulary.placeholders else ""
    lines = ["#JSGF V1.0;", "grammar answer;",
             f"public <answer> = {articles} {slots['before']}({noun}){slots['after']}{ordinal};",
             "<relation> = " + " | ".join(f"<{r.value}>" for r in vocabulary.relations) + ";",
             *(f"<{r.value}> = {' | '.join(p)};" for r, p in vocabulary.relations.items()), *rules]
    if ordinal:
        lines.append(f"<ordinal> = {' | '.join(vocabulary.ordinals)};")
    return "\n".join(lines) + "\n"


def object_phrases_in(vocabulary: Vocabulary, context: SceneContext | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The spoken phrases (synonyms included) the subject and the reference may take in `context`.

    A slot whose context names no object of the vocabulary (say, only unnameable held-out
    objects on the table) stays open: the instruction then fails later with a clear message
    instead of the grammar being empty.
    """
    def phrases(names: frozenset[str] | None) -> tuple[str, ...]:
        chosen = tuple(p for name, spoken in vocabulary.objects.items() if names is None or name in names for p in spoken)
        return chosen or vocabulary.object_phrases()

    context = context or SceneContext()
    return phrases(context.subjects), phrases(context.references)


# --- Vosk phrase list ----------------------------------------------------------------------


UNKNOWN_WORD = "[unk]"


def compile_vosk_phrases(vocabulary: Vocabulary, context: SceneContext | None = None) -> list[str]:
    """Vosk's runtime grammar: every phrase, plus "[unk]" so out-of-vocabulary speech shows up.

    Vosk takes a phrase list, not an order, so a `context` can only drop the object phrases that
    neither slot may take.
    """
    if context is not None and context.answers:
        return sorted(answer_phrases(vocabulary)) + [UNKNOWN_WORD]
    phrases = set(vocabulary.phrases())
    if context is None or not context.controls:
        phrases -= set(vocabulary.control_phrases())
    if context is None or not context.referring:
        phrases -= set(vocabulary.referring_phrases())
    if context is not None and not context.is_open:
        subjects, references = object_phrases_in(vocabulary, context)
        phrases = (phrases - set(vocabulary.object_phrases())) | set(subjects) | set(references)
    return sorted(phrases) + [UNKNOWN_WORD]


# --- parser tables -------------------------------------------------------------------------


class PhraseKind(str, Enum):
    OBJECT = "object"
    RELATION = "relation"
    VERB = "verb"
    ARTICLE = "article"
    FILLER = "filler"
    COLOR = "color"
    SIZE = "size"
    PLACE = "place"
    NEIGHBOUR = "neighbour"
    ORDINAL = "ordinal"
    PLACEHOLDER = "placeholder"
    CONTROL = "control"


@dataclass(frozen=True)
class Phrase:
    """One entry of the keyword table: what kind of phrase, and its canonical value."""

    kind: PhraseKind
    value: str  # canonical object name, relation id, or the phrase itself


@dataclass(frozen=True)
class PhraseTable:
    """Token tuple -> Phrase, with the longest phrase length for longest-match spotting."""

    entries: dict[tuple[str, ...], Phrase]
    longest: int


def compile_phrase_table(vocabulary: Vocabulary) -> PhraseTable:
    """Index every phrase by its tokens; one token sequence may mean only one thing."""
    entries: dict[tuple[str, ...], Phrase] = {}

    def add(phrase: str, entry: Phrase) -> None:
        key = tuple(phrase.split())
        if key in entries and entries[key] != entry:
            raise GrammarError(f"phrase {phrase!r} is both {entries[key]} and {entry}")
        entries[key] = entry

    for name, phrases in vocabulary.objects.items():
        for phrase in phrases:
            add(phrase, Phrase(PhraseKind.OBJECT, name))
    for relation, phrases in vocabulary.relations.items():
        for phrase in phrases:
            add(phrase, Phrase(PhraseKind.RELATION, relation.value))
    for kind, table in ((PhraseKind.COLOR, vocabulary.colors), (PhraseKind.SIZE, vocabulary.sizes),
                        (PhraseKind.PLACE, vocabulary.places)):
        for term, phrases in table.items():
            for phrase in phrases:
                add(phrase, Phrase(kind, term))
    for term, phrases in vocabulary.controls.items():
        for phrase in phrases:
            add(phrase, Phrase(PhraseKind.CONTROL, term))
    for kind, phrases in (
        (PhraseKind.NEIGHBOUR, vocabulary.neighbours),
        (PhraseKind.ORDINAL, vocabulary.ordinals),
        (PhraseKind.PLACEHOLDER, vocabulary.placeholders),
        (PhraseKind.VERB, vocabulary.verbs),
        (PhraseKind.ARTICLE, vocabulary.articles),
        (PhraseKind.FILLER, vocabulary.fillers),
    ):
        for phrase in phrases:
            add(phrase, Phrase(kind, phrase))
    return PhraseTable(entries=entries, longest=max(len(k) for k in entries))
