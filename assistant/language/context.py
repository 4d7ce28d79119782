"""What can be said here: the objects an instruction may name in the current scene.

A person only asks for what the robot can do: put the object it holds (or one it could be handed)
next to, on or in something on the table. `assistant run` refuses anything else anyway ("there
is no bowl on the table"), so the recognizer may as well listen for those instructions only: a
grammar over 4 references instead of 20 objects leaves far fewer words to confuse (ball/bowl,
box/book; measured in docs/speech.md, "Speech accuracy"). The parser is unchanged: it still reads every
object word, so typed text is never restricted.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class SceneContext:
    """Canonical object names the subject and the reference may take; None: any object."""

    subjects: frozenset[str] | None = None
    references: frozenset[str] | None = None
    controls: bool = False
    """Listen for the session's control words too ("undo", "stop", "again", "yes", "no")."""
    answers: bool = False
    """Listen for nothing but an answer to a yes/no question ("yes", "no", "stop", "cancel"): while the session
    asks back what it was unsure of, an instruction word cannot be heard into the answer."""
    referring: bool = False
    """Listen for the words that tell objects of one type apart ("the red mug", "the mug on the left"): only
    where a type appears more than once. They make the decoder several times slower and it gets fewer
    instructions right (docs/referring.md has the measurement)."""

    @staticmethod
    def restricted(subjects: Iterable[str] | None, references: Iterable[str] | None) -> SceneContext:
        return SceneContext(None if subjects is None else frozenset(subjects),
                            None if references is None else frozenset(references))

    @property
    def is_open(self) -> bool:
        return (self.subjects is None and self.references is None and not self.controls and not self.referring
                and not self.answers)

    def describe(self) -> str:
        def names(values: frozenset[str] | None) -> str:
            return "any object" if values is None else ", ".join(sorted(values))

        return f"subject: {names(self.subjects)}; reference: {names(self.references)}"
