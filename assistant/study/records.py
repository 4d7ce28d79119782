"""The typed record of one study trial: what a replay appends to its log, one JSON line each.

Format "assistant-study-trial/1". A record holds everything a researcher needs to re-read a
trial without re-running it: who (participant, trial index), what was asked (text, audio files,
recognized transcript, parsed slots), where (the scene), what the robot did (pixel, 3-D target,
per-stage outcomes and timings), and how it was judged (success, Likert 1-10, rater).

`failure_stage` names the stage that made a failed trial fail, one of `FAILURE_STAGES`:

* speech: the recognizer rejected every try (the original and up to two repeats), or it heard a
  different, well-formed instruction (which a real robot would have carried out);
* parsing: the (typed or recognized) text is not an instruction of the grammar;
* scene: the instruction does not fit the scene (should not happen for a made study);
* perception: the camera cannot see the reference (or a subject to pick), or too little of it
  to use ("I cannot see the box from here"; the arm does not move);
* grasp_ik, plan_pregrasp, pregrasp, grasp_descend, close, grasp_check, lift, lift_check: the
  pick of a subject that started on the table (`study make --pick`) failed at that stage
  (`assistant.stages.PICK_STAGES`, `assistant.motion.pick`); grasp_ik also when the perceived
  subject is too wide for the gripper (no grasp is chosen); the object is then not placed;
* no_reachable_place: no pixel of the map is free, on the table and reachable;
* planning: IK or the motion planner failed (`assistant.stages.PLANNING_STAGES`: ik, plan_approach,
  check_home, plan_home);
* execution: any other stage of the arm failed (approach, descend, release, retreat, home, settle);
* wrong_relation: the arm finished but the rater says the asked relation does not hold;
* disturbed: the place pushed, tipped or threw off the table another object (the "disturbance"
  stage names them).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from assistant.errors import UsageError
from assistant.relation import Relation
from assistant.stages import OK, PICK_STAGES, PLANNING_STAGES, REACH_STAGES, Stage
from assistant.study.study_file import SUBJECT_STARTS

RECORD_FORMAT = "assistant-study-trial/1"
PICK_FAILURES = tuple(stage.value for stage in PICK_STAGES)
FAILURE_STAGES = ("speech", "parsing", "scene", "perception", *PICK_FAILURES, "no_reachable_place", "planning",
                  "execution", "wrong_relation", "disturbed")


class RecordError(UsageError):
    """A trial record with a missing or invalid field (the message names it)."""


@dataclass(frozen=True)
class SpeechTry:
    """One spoken attempt: the synthesized file, what the recognizer made of it, and why it was not taken."""

    audio: str
    speed: int
    transcript: str | None
    accepted: bool
    error: str = ""
    seconds: float = 0.0
    asked_back: bool = False
    """The recognizer was unsure (confirm band) and asked "Did you say ...?"; `answer` is what the participant said."""
    answer: str | None = None
    confirmed: bool = False
    """Asked back, answered "yes", and the answer heard as yes: taken (then `accepted` is True too)."""


@dataclass(frozen=True)
class TrialRecord:
    participant: str
    trial: int
    text: str
    """What the participant said (or typed)."""
    relation: str
    subject: str
    reference: str
    scene: dict[str, Any]
    speech_mode: str
    """"text" (typed, parsed directly) or "audio" (synthesized and recognized)."""
    robot: str
    heatmaps: str
    """Which maps the requested source resolved to ("oracle", or a model name)."""
    heatmap_model: str | None
    """Model version of learned heatmaps (None for the oracle)."""
    success: bool
    likert: int | None
    """1-10; None when nothing was placed (see the report for how that is counted)."""
    rater: str
    failure_stage: str | None
    seconds: float
    transcript: str | None = None
    parsed: dict[str, str] | None = None
    """The slots the assistant understood (subject, reference, relation), None if it understood nothing."""
    speech_tries: tuple[SpeechTry, ...] = ()
    pixel: tuple[int, int] | None = None
    target: tuple[float, float, float] | None = None
    stages: tuple[dict[str, Any], ...] = ()
    message: str = ""
    assistant_version: str = ""
    seed: int = 0
    subject_start: str = "gripper"
    """Where the subject started (the study's `subject_start`): "gripper" (handed over; older logs) or "table"
    (picked first: `picked` says how that went)."""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.participant, str) or not self.participant:
            raise RecordError("trial record: participant must be a non-empty string")
        if not isinstance(self.trial, int) or isinstance(self.trial, bool) or self.trial < 0:
            raise RecordError(f"trial record: trial must be an integer >= 0, got {self.trial!r}")
        try:
            Relation.parse(self.relation)
        except ValueError as error:
            raise RecordError(f"trial record: {error}") from None
        if not isinstance(self.success, bool):
            raise RecordError(f"trial record: success must be true or false, got {self.success!r}")
        if self.likert is not None and (isinstance(self.likert, bool) or not isinstance(self.likert, int)
                                        or not 1 <= self.likert <= 10):
            raise RecordError(f"trial record: likert must be an integer 1..10 or null, got {self.likert!r}")
        if self.failure_stage is not None and self.failure_stage not in FAILURE_STAGES:
            raise RecordError(f"trial record: failure_stage {self.failure_stage!r}: "
                              f"choose one of {', '.join(FAILURE_STAGES)}")
        if self.success and self.failure_stage is not None:
            raise RecordError("trial record: a successful trial has no failure_stage")
        if not self.success and self.failure_stage is None:
            raise RecordError("trial record: a failed trial names its failure_stage")
        if self.speech_mode not in ("text", "audio"):
            raise RecordError(f"trial record: speech_mode must be text or audio, got {self.speech_mode!r}")
        if self.subject_start not in SUBJECT_STARTS:
            raise RecordError(f"trial record: subject_start must be one of {', '.join(SUBJECT_STARTS)}, "
                              f"got {self.subject_start!r}")

    @property
    def pick_tried(self) -> bool:
        """A pick from the table ran (its first stage is in the record)."""
        return any(s.get("stage") == Stage.GRASP_IK for s in self.stages) or self.failure_stage == Stage.GRASP_IK

    @property
    def picked(self) -> bool:
        """The pick ran to its end: the subject was lifted and still felt in the hand."""
        return any(s.get("stage") == Stage.LIFT_CHECK and s.get("status") == OK for s in self.stages)

    @property
    def key(self) -> tuple[str, int]:
        return (self.participant, self.trial)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["speech_tries"] = [asdict(t) for t in self.speech_tries]
        data["pixel"] = list(self.pixel) if self.pixel is not None else None
        data["target"] = [round(v, 4) for v in self.target] if self.target is not None else None
        data["stages"] = list(self.stages)
        data["seconds"] = round(self.seconds, 3)
        return {"format": RECORD_FORMAT, **data}

    @classmethod
    def from_json(cls, data: dict[str, Any], where: str = "trial record") -> "TrialRecord":
        if data.get("format") != RECORD_FORMAT:
            raise RecordError(f"{where}: format {data.get('format')!r} is not {RECORD_FORMAT}")
        fields = {k: v for k, v in data.items() if k != "format"}
        try:
            fields["speech_tries"] = tuple(SpeechTry(**t) for t in fields.get("speech_tries", ()))
            for name in ("pixel", "target"):
                if fields.get(name) is not None:
                    fields[name] = tuple(fields[name])
            fields["stages"] = tuple(fields.get("stages", ()))
            return cls(**fields)
        except TypeError as error:
            raise RecordError(f"{where}: {error}") from None


def failure_stage_of(stages: list[dict[str, Any]] | tuple[dict[str, Any], ...]) -> str:
    """The failure category of a finished (unsuccessful) pipeline run, from its stage outcomes.

    A failed pick stage names itself (the arm may have gone home after it; nothing was placed).
    Otherwise the last stage that did not succeed decides (earlier candidates may have failed and a
    later one been tried); if every stage of the arm succeeded, another object was knocked about
    (a "disturbance" stage) or the rater judged the relation wrong.
    """
    failed = [s["stage"] for s in stages if s.get("status", OK) != OK and s["stage"] != Stage.DISTURBANCE]
    pick = next((stage for stage in failed if stage in PICK_FAILURES), None)
    if pick is not None:
        return str(pick)
    if not failed:
        return "disturbed" if any(s["stage"] == Stage.DISTURBANCE for s in stages) else "wrong_relation"
    last = failed[-1]
    if last in REACH_STAGES:
        return "no_reachable_place"
    if last in PLANNING_STAGES:
        return "planning"
    return "execution"
