"""The simulated rater: how a study participant would judge a placement, from the final scene.

Success (the paper's binary rating): after the object settles, the oracle says the asked relation
holds, the object stands upright (its up axis within 30 degrees of vertical) and it is still on
the table (not fallen to the floor).

Likert 1-10 (the paper's 10-point scale, which "helps rate ambiguous placements such as a top
left or diagonal placement for left"): from the oracle's graded score s of the asked relation.
A success maps s in (0.5, 1] onto 6..10 (a clear, central placement earns 10; a barely-left,
mostly-in-front one earns 6); a failure maps the near-miss score s in [0, 0.5] onto 1..5 (a
diagonal that just misses "left" still earns 5, an object on the wrong side 1). A knocked-over
or fallen object scores 1.

Disturbance: a participant would not call a place a success that knocked something else about.
Every other object is compared before and after (`find_disturbances`): moved more than
`MOVE_TOLERANCE` (3 cm, beyond the nudge of setting an object down on or in it), tipped (its up
axis turned more than 30 degrees; balls roll, so not for spheres) or fallen off the table. Any
of these makes the place a failure; a tipped or fallen object scores 1, a moved one at most 5.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TextIO

import numpy as np

from assistant.relation import Relation
from assistant.scene.relations import RelationJudgement
from assistant.scene.world import TABLE_HEIGHT


@dataclass(frozen=True)
class Rating:
    """One rater's verdict on one placement."""

    success: bool
    likert: int
    score: float
    """The oracle's graded score of the asked relation after settling."""
    upright: bool
    on_table: bool
    rater: str = "simulated"
    disturbed: tuple["Disturbance", ...] = ()
    """Other objects the place knocked about (empty: none)."""

    def to_json(self) -> dict:
        data = {"success": self.success, "likert": self.likert, "score": round(self.score, 4),
                "upright": self.upright, "on_table": self.on_table, "rater": self.rater}
        if self.disturbed:
            data["disturbed"] = [d.to_json() for d in self.disturbed]
        return data


MOVE_TOLERANCE = 0.03
"""How far (metres) another object may move before the place counts as having disturbed it."""
TIP_ANGLE = math.radians(30)
"""How far another object's up axis may turn before it counts as tipped over."""


@dataclass(frozen=True)
class Disturbance:
    """Another object a place knocked about: how far it moved, and whether it tipped over or fell off the table."""

    name: str
    moved: float
    tipped: bool
    fell: bool

    def describe(self) -> str:
        what = "fell off the table" if self.fell else "was tipped over" if self.tipped else "was pushed"
        return f"the {self.name} {what} ({self.moved * 100:.0f} cm)"

    def to_json(self) -> dict:
        return {"name": self.name, "moved": round(self.moved, 4), "tipped": self.tipped, "fell": self.fell}


Pose = tuple[np.ndarray, np.ndarray]
"""An object's position (3,) and rotation world_R_object (3, 3), as `World.pose` gives them."""


def find_disturbances(before: Mapping[str, Pose], after: Mapping[str, Pose], bottoms: Mapping[str, float],
                      round_objects: frozenset[str] = frozenset()) -> tuple[Disturbance, ...]:
    """The objects of `before` that `after` finds moved beyond `MOVE_TOLERANCE`, tipped or fallen.

    `bottoms` holds each object's lowest point after; below the table top by 5 cm it has fallen.
    Objects in `round_objects` (balls) roll, so their turn is not counted as tipping.
    """
    found = []
    for name, (position, rotation) in before.items():
        new_position, new_rotation = after[name]
        moved = float(np.linalg.norm(np.asarray(new_position) - np.asarray(position)))
        turn = float(np.clip(np.dot(np.asarray(rotation)[:, 2], np.asarray(new_rotation)[:, 2]), -1.0, 1.0))
        tipped = name not in round_objects and math.acos(turn) > TIP_ANGLE
        fell = bottoms[name] < TABLE_HEIGHT - 0.05
        if moved > MOVE_TOLERANCE or tipped or fell:
            found.append(Disturbance(name, moved, tipped, fell))
    return tuple(found)


def with_disturbances(rating: Rating, disturbed: tuple[Disturbance, ...]) -> Rating:
    """The rating once other objects were found knocked about: a failure, 1 if any tipped or fell, else at most 5."""
    if not disturbed:
        return rating
    worst = 1 if any(d.tipped or d.fell for d in disturbed) else min(rating.likert, 5)
    return replace(rating, success=False, likert=min(rating.likert, worst), disturbed=tuple(disturbed))


def rate_placement(judgement: RelationJudgement, relation: Relation, up_z: float, bottom_z: float) -> Rating:
    """Rate a settled placement: the oracle's verdict for (subject, reference), the subject's up-axis z and bottom height."""
    score = float(judgement.scores[relation])
    upright = up_z >= math.cos(math.radians(30))
    on_table = bottom_z >= TABLE_HEIGHT - 0.05
    holds = judgement.holds(relation)
    success = holds and upright and on_table
    likert = likert_from_score(score, holds) if upright and on_table else 1
    return Rating(success=success, likert=likert, score=score, upright=upright, on_table=on_table)


def likert_from_score(score: float, holds: bool) -> int:
    """The module docstring's mapping of the oracle's graded score onto 6..10 (holds) or 1..5 (does not)."""
    if holds:
        return int(6 + round(4 * min(max((score - 0.5) / 0.5, 0.0), 1.0)))
    return int(1 + round(4 * min(max(score / 0.5, 0.0), 1.0)))


def ask_human_rating(answers: TextIO, prompts: TextIO, suggested: Rating | None = None) -> Rating:
    """Ask the person for a Likert score (1-10) and success (y/n), as the study's participants gave.

    Invalid answers are asked again. End of input keeps what was answered so far and takes the
    simulated rater's suggestion for the rest, so a closed stdin never loses the trial; the rater
    then says whose verdict the record holds: "human" only when the person gave both answers,
    "human+simulated" when only one, and the suggestion's own rater ("simulated") when none (no
    terminal, `</dev/null`, or nothing but invalid answers).
    """
    def ask(question: str, parse):
        while True:
            prompts.write(question)
            prompts.flush()
            line = answers.readline()
            if not line:
                return None
            value = parse(line.strip().lower())
            if value is not None:
                return value
            prompts.write("  please answer as asked\n")

    def likert(text: str) -> int | None:
        return int(text) if text.isdigit() and 1 <= int(text) <= 10 else None

    def yes_no(text: str) -> bool | None:
        return {"y": True, "yes": True, "n": False, "no": False}.get(text)

    base = suggested or Rating(success=False, likert=1, score=0.0, upright=True, on_table=True)
    score = ask("Your rating of this placement, 1 (bad) to 10 (perfect): ", likert)
    success = ask("Was it a success? [y/n]: ", yes_no)
    if score is None and success is None:
        return base
    rater = "human" if score is not None and success is not None else "human+simulated"
    return replace(base, likert=score if score is not None else base.likert,
                   success=success if success is not None else base.success, rater=rater)
