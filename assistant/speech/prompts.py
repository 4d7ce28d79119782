"""Instruction sentences drawn from the grammar, for recordings and for enrolment prompts.

One generator for both, so what a person is asked to read when enrolling is phrased like what the
regression recordings say: every verb, relation phrase and object phrase (synonyms too) in turn,
with the politeness openings and closings a speaker adds.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from assistant.language.grammar import Vocabulary

OPENINGS = ("", "", "", "please", "robot", "could you", "can you", "would you", "robot please")
CLOSINGS = ("", "", "", "please", "for me", "for me please")



@dataclass(frozen=True)
class EnrolmentSettings:
    """Which prompts an enrolment asks for: `sentences` instructions and `negatives` off-topic lines, drawn with
    `seed` (`speech.enrolment.enrol` records them, so a resumed enrolment asks the same ones)."""

    sentences: int = 200
    negatives: int = 12
    seed: int = 0

    def to_json(self) -> dict:
        return {"sentences": self.sentences, "negatives": self.negatives, "seed": self.seed}


def instruction_sentences(vocabulary: Vocabulary, count: int, rng: random.Random) -> list[dict]:
    """`count` sentences cycling through every verb, relation phrase and object phrase.

    Each is {"text", "subject", "reference", "relation"} with canonical names; the subject and
    reference always differ. Deterministic for a given `rng` state.
    """
    objects = [(p, name) for name, phrases in vocabulary.objects.items() for p in phrases]
    relations = [(p, r.value) for r, phrases in vocabulary.relations.items() for p in phrases]
    subjects = objects[:]
    references = objects[:]
    rng.shuffle(subjects)
    rng.shuffle(references)
    items = []
    for i in range(count):
        verb = vocabulary.verbs[i % len(vocabulary.verbs)]
        relation_phrase, relation = relations[i % len(relations)]
        subject_phrase, subject = subjects[i % len(subjects)]
        k = i
        while references[k % len(references)][1] == subject:
            k += 1
        reference_phrase, reference = references[k % len(references)]
        article = lambda: rng.choice(("the", "the", "the", "a", ""))  # noqa: E731
        words = [rng.choice(OPENINGS), verb, article(), subject_phrase, relation_phrase,
                 article(), reference_phrase, rng.choice(CLOSINGS)]
        text = " ".join(w for w in words if w)
        items.append({"text": text, "subject": subject, "reference": reference, "relation": relation})
    return items
