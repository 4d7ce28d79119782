"""The stages of carrying out an instruction, and the outcome each one records.

One vocabulary from the motion code up to the trial record: `assistant.motion.place` records
the stages of the arm, `assistant.pipeline.run` those around it, and both append the same
`StageOutcome` to one `StageLog`; the trial record (`assistant run --json`, the study logs)
serializes them as ``{"stage", "status", "seconds"[, "message"]}``.

    log = StageLog()
    with log.timed(Stage.IK) as stage:
        poses, status, message = place_poses(...)
        stage.report(status, message)        # not reported: the stage is "ok"
    log.outcomes                             # (StageOutcome(Stage.IK, "out_of_reach", 0.02, "..."),)

A status is "ok" or the name of what went wrong: a `MotionStatus` value for the arm's stages
(out_of_reach, in_collision, no_path, execution_failed), "disturbed" for the disturbance check.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from enum import Enum, StrEnum

OK = "ok"


class Stage(StrEnum):
    """A stage of one instruction's run, in the order they run (each value is its serialized name)."""

    SCENE = "scene"
    """Plan how the robot gets its subject (held, handed over or picked from the table) in the world built."""
    PERCEPTION = "perception"
    """Render, sense through the sensor model, build the scene model, find the reference."""
    HEATMAPS = "heatmaps"
    """Predict the relation heatmaps (Spatial-RelNet, the oracle or a flat map)."""
    SAMPLING = "sampling"
    """Draw candidate places from heatmap x placement mask."""
    PLANNING_SCENE = "planning_scene"
    """Build the perceived planning scene (perceived knowledge only)."""
    CLEAR = "clear"
    """Straight up out of the clearance margins first: the arm was halted close to something (barge-in)."""
    REACH = "reach"
    """The exact IK and collision check of the candidates up to the next feasible one."""
    GRASP_IK = "grasp_ik"
    """Top-down grasp and pre-grasp poses of a subject on the table (`assistant.motion.pick`)."""
    PLAN_PREGRASP = "plan_pregrasp"
    """OMPL plan to the pre-grasp pose above the subject."""
    PREGRASP = "pregrasp"
    """Execute it, the gripper open."""
    GRASP_DESCEND = "grasp_descend"
    """The straight segment down around the subject."""
    CLOSE = "close"
    """The fingers close on the subject."""
    GRASP_CHECK = "grasp_check"
    """The hand feels the grasp (finger contacts and width) before it lifts."""
    LIFT = "lift"
    """Straight up with the subject."""
    LIFT_CHECK = "lift_check"
    """The subject followed the hand (still felt between the fingers)."""
    IK = "ik"
    """Top-down place pose and approach pose, collision-free, for the first yaw that allows them."""
    PLAN_APPROACH = "plan_approach"
    """OMPL plan to the approach pose (in other IK branches when there is no path to the first)."""
    CHECK_HOME = "check_home"
    """A plan home past the object as if it were already placed, before the arm moves."""
    APPROACH = "approach"
    """Execute the approach plan."""
    DESCEND = "descend"
    """The straight joint segment down to the place pose, executed slowly."""
    RELEASE = "release"
    """Open the gripper and let the object go."""
    RETREAT = "retreat"
    """Straight back up to the approach pose."""
    PLAN_HOME = "plan_home"
    """OMPL plan back to the home configuration."""
    HOME = "home"
    """Execute the plan home."""
    SETTLE = "settle"
    """Physics runs until everything rests; the placing error is measured."""
    RATING = "rating"
    """The simulated rater judges the relation."""
    DISTURBANCE = "disturbance"
    """Other objects pushed, tipped or thrown off the table (recorded only when there are any)."""


PLANNING_STAGES = frozenset({Stage.IK, Stage.PLAN_APPROACH, Stage.CHECK_HOME, Stage.PLAN_HOME})
"""Stages that decide where and how the arm moves without moving it."""
REACH_STAGES = frozenset({Stage.SAMPLING, Stage.REACH})
"""Stages that find a place the arm can reach."""
PICK_STAGES = (Stage.GRASP_IK, Stage.PLAN_PREGRASP, Stage.PREGRASP, Stage.GRASP_DESCEND, Stage.CLOSE,
               Stage.GRASP_CHECK, Stage.LIFT, Stage.LIFT_CHECK)
"""The stages of a pick from the table (`assistant.motion.pick`), in the order they run; the last one ok: picked."""


@dataclass(frozen=True)
class StageOutcome:
    """One stage that ran: which, how it ended, its wall-clock time and why it failed (if it did)."""

    stage: Stage
    status: str
    """"ok", or what went wrong (see the module docstring)."""
    seconds: float
    message: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "stage", Stage(self.stage))
        if isinstance(self.status, Enum):  # a MotionStatus: keep its serialized value
            object.__setattr__(self, "status", self.status.value)

    @property
    def ok(self) -> bool:
        return self.status == OK

    def to_json(self) -> dict:
        data = {"stage": self.stage.value, "status": self.status, "seconds": round(self.seconds, 4)}
        if self.message:
            data["message"] = self.message
        return data


class StageReport:
    """What the body of a `StageLog.timed` block says about its stage (ok unless reported otherwise)."""

    def __init__(self) -> None:
        self.status: str = OK
        self.message = ""

    def report(self, status: str | Enum, message: str = "") -> None:
        self.status = status.value if isinstance(status, Enum) else status
        self.message = message


class StageLog:
    """The outcomes of the stages that ran, in order."""

    def __init__(self) -> None:
        self._outcomes: list[StageOutcome] = []

    @contextmanager
    def timed(self, stage: Stage) -> Iterator[StageReport]:
        """Time the block as `stage`; its outcome is appended when the block ends without an exception."""
        report = StageReport()
        started = time.perf_counter()
        yield report
        self._outcomes.append(StageOutcome(stage, report.status, time.perf_counter() - started, report.message))

    def extend(self, outcomes: Iterable[StageOutcome]) -> None:
        """Append stages timed elsewhere (a place's stages to the run's)."""
        self._outcomes.extend(outcomes)

    @property
    def outcomes(self) -> tuple[StageOutcome, ...]:
        return tuple(self._outcomes)

    @property
    def failed(self) -> bool:
        """The last stage did not end ok."""
        return bool(self._outcomes) and not self._outcomes[-1].ok
