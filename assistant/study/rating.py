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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TextIO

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

    def to_json(self) -> dict:
        return {"success": self.success, "likert": self.likert, "score": round(self.score, 4),
                "upright": self.upright, "on_table": self.on_table, "rater": self.rater}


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

    Invalid answers are asked again; end of input keeps what was answered so far and takes the
    simulated rater's suggestion for the rest, so a closed stdin never loses the trial.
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
    return replace(base, likert=score if score is not None else base.likert,
                   success=success if success is not None else base.success, rater="human")
