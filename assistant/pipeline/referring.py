"""Which scene objects an instruction's words mean, before anything moves: object ids, or a question.

    subject_id, reference_id = resolve_slots(instruction, scene, observation, held="ball", pick=False)

A scene may hold several objects of one type ("mug_1", "mug_2"); the instruction names types and
describes them ("the red mug on the left"). The reference is resolved among the perceived objects
of its type (`assistant.perception.referents`); so is the subject when it is picked from the
table. Words that fit several objects, or none, raise `ClarificationNeeded` (exit 8) with the
question and its candidates: `assistant run` prints it and stops; `assistant session` asks it
and answers with `assistant.perception.referents.answer`, then passes the chosen ids back in the
request (`RunRequest.reference_id`, `subject_id`). A type the scene holds but the camera does not
show is a `CannotSeeError` (exit 8): "I cannot see the box from here".
"""

from __future__ import annotations

from assistant.errors import AssistantError
from assistant.language.instruction import Instruction
from assistant.perception.referents import Clarification, Referent, resolve_description, scene_facts
from assistant.perception.scene_model import PerceivedScene
from assistant.scene.camera import Observation


class ClarificationNeeded(AssistantError):
    """The words fit several objects, or none: the question to ask, with its candidates; nothing moved."""

    exit_code = 8

    def __init__(self, clarification: Clarification, slot: str) -> None:
        self.clarification = clarification
        self.slot = slot
        hint = ""
        if clarification.candidates:
            example = clarification.candidates[0].label.phrase(clarification.kind)
            hint = f" Say which, e.g. \"{example}\"."
        super().__init__(f"{clarification.question}{hint} Nothing was moved.")


def resolve_slots(instruction: Instruction, scene: PerceivedScene, observation: Observation, *, held: str | None,
                  pick: bool, reference_id: str | None = None, subject_id: str | None = None) -> tuple[str, str]:
    """The ids of the subject and the reference (see the module docstring).

    `held`: the id of the object in the gripper (it is the subject; nothing to resolve), or None.
    `pick`: the subject stands on the table and is resolved among the objects of its type. Ids
    given (`reference_id`, `subject_id`: an answered question) are taken as they are.
    """
    facts = None
    if reference_id is None:
        facts = scene_facts(scene, observation, exclude=(held,) if held else ())
        outcome = resolve_description(instruction.described("reference"), facts, frozenset({held} if held else ()))
        reference_id = _chosen(outcome, "reference", scene)
    if subject_id is None:
        if held is not None or not pick:
            subject_id = held or instruction.subject
        else:
            facts = facts or scene_facts(scene, observation)
            outcome = resolve_description(instruction.described("subject"), facts, frozenset({reference_id}))
            subject_id = _chosen(outcome, "subject", scene)
    return subject_id, reference_id


def _chosen(outcome: Referent | Clarification, slot: str, scene: PerceivedScene) -> str:
    if isinstance(outcome, Referent):
        return outcome.object_id
    if outcome.reason == "absent":  # the scene holds it (the run checked) but the camera does not show it
        scene.require(outcome.kind)  # "I cannot see the box from here (only 12 pixels of it are visible)"
    raise ClarificationNeeded(outcome, slot)
