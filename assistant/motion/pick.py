"""Pick an object from the table top-down: approach, close, lift, with the grasp felt before moving on.

`pick` runs these stages (`assistant.stages.Stage`), each recording a `StageOutcome`, and stops at
the first that fails:

1. `grasp_ik`       top-down grasp pose (`GraspTarget`, chosen from the perceived object) and the
                    pre-grasp pose above it; the first yaw whose pre-grasp pose is collision-free
                    and whose descent is free of everything but the object itself wins;
2. `plan_pregrasp`  OMPL plan from the current configuration to the pre-grasp pose;
3. `pregrasp`       execute it, the gripper open;
4. `grasp_descend`  the straight segment down around the object, slowly;
5. `close`          the fingers close on it (position control against their force limit);
6. `grasp_check`    the hand feels the grasp: at least two gripper links touch the object (its
                    contacts) and the fingers stopped open, not shut on nothing (their width);
                    the object is then fixed to the tool where the fingers hold it (`Robot.grip`);
7. `lift`           straight up `lift_height`, slowly;
8. `lift_check`     the object followed the hand: the fingers still touch it and stay open.

A failed check opens the hand again and leaves the object where it is (`grasp_missed`,
`grasp_slipped`). Collision checks run in the `PlanningScene` when one is given (perceived
knowledge), else against the physics world's bodies; the arm moves in the physics world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistant.motion.execution import execute, time_parameterize
from assistant.motion.grasp import GraspSettings, GraspTarget
from assistant.motion.ik import IKSettings, solve_ik, top_down_pose
from assistant.motion.place import collision_robot
from assistant.motion.planning import (
    DEFAULT_PLANNER,
    MotionStatus,
    get_collision_fn,
    get_extend_fn,
    plan_joint_motion,
    segment_is_free,
    world_obstacles,
)
from assistant.motion.planning_scene import PlanningScene
from assistant.motion.robot import Robot
from assistant.stages import OK, Stage, StageLog, StageOutcome


@dataclass(frozen=True)
class PickSettings:
    grasp: GraspSettings = GraspSettings()
    margin: float = 0.01
    """Clearance the arm keeps from the table and the objects while moving, metres."""
    planner: str = DEFAULT_PLANNER
    plan_timeout: float = 2.0
    resolution: float = 0.02
    speed: float = 0.4
    """Joint speed limit of the descent and the lift, rad/s."""
    close_seconds: float = 0.5
    """Simulated time the fingers get to close."""
    min_open: float = 0.15
    """Fraction of the object's perceived width the fingers must still stand open by after closing
    (less: they shut past it, on nothing or on a sliver)."""
    ik: IKSettings = IKSettings()


@dataclass(frozen=True)
class PickOutcome:
    name: str
    stages: tuple[StageOutcome, ...]
    yaw: float | None = None

    @property
    def status(self) -> str:
        """The first stage that did not succeed, else "ok"."""
        return next((s.status for s in self.stages if not s.ok), OK)

    @property
    def success(self) -> bool:
        """Every stage ran and ended ok, the lift check last."""
        return self.status == OK and any(s.stage is Stage.LIFT_CHECK for s in self.stages)

    @property
    def moved(self) -> bool:
        """The arm moved (it may need to go home again)."""
        return any(s.stage is Stage.PREGRASP for s in self.stages)


def _felt(robot: Robot, target: GraspTarget, settings: PickSettings) -> tuple[bool, str]:
    """Does the hand hold the object? Two touching gripper links (one for a gripper without fingers)
    and fingers that stopped open."""
    touching = robot.touching_links(target.body)
    width = robot.finger_width()
    needed = 2 if robot.gripper else 1
    if len(touching) < needed:
        return False, (f"{len(touching)} gripper link(s) touch the {target.name} (need {needed}); "
                       f"fingers {width * 100:.1f} cm apart")
    if robot.gripper and width < settings.min_open * target.width:
        return False, f"the fingers shut to {width * 100:.1f} cm ({target.name}: {target.width * 100:.1f} cm)"
    return True, f"fingers {width * 100:.1f} cm apart, {len(touching)} links touch"


def pick(robot: Robot, target: GraspTarget, settings: PickSettings = PickSettings(),
         planning: PlanningScene | None = None) -> PickOutcome:
    """Pick `target` (see the module docstring); the robot holds it when the outcome succeeds."""
    log = StageLog()
    kin = robot.kinematics
    grasp = settings.grasp
    checker = collision_robot(robot, planning)
    everything = world_obstacles(checker)
    around = world_obstacles(checker, exclude=(target.name,))  # the fingers go round the object itself
    extend = get_extend_fn(settings.resolution)

    def done(yaw: float | None = None) -> PickOutcome:
        return PickOutcome(target.name, log.outcomes, yaw)

    def run(path: np.ndarray) -> object:
        return execute(robot, time_parameterize(path, settings.speed))

    with log.timed(Stage.GRASP_IK) as stage:
        chosen = None
        reasons = []
        with checker.saved_state():
            free = get_collision_fn(checker, everything, margin=settings.margin)
            free_around = get_collision_fn(checker, around, margin=settings.margin)
            position = np.array([*target.center, target.tcp_z])
            for yaw in target.yaws:
                at = solve_ik(kin, top_down_pose(position, yaw), seeds=[robot.configuration(), *kin.seeds],
                              settings=settings.ik)
                if not at.success:
                    reasons.append("grasp pose out of reach")
                    continue
                above = solve_ik(kin, top_down_pose(position + [0, 0, grasp.approach_height], yaw), seeds=[at.q],
                                 settings=settings.ik)
                if not above.success:
                    reasons.append("pre-grasp pose out of reach")
                    continue
                if free(above.q):
                    reasons.append("pre-grasp pose in collision")
                    continue
                if free_around(at.q) or not segment_is_free(above.q, at.q, extend, free_around):
                    reasons.append("descent in collision")
                    continue
                chosen = (yaw, at.q, above.q)
                break
        if chosen is None:
            reach = all(r.endswith("out of reach") for r in reasons)
            stage.report(MotionStatus.OUT_OF_REACH if reach else MotionStatus.IN_COLLISION,
                         f"no grasp of the {target.name}: " + "; ".join(sorted(set(reasons))))
    if chosen is None:  # after the block: the stage is logged when it ends
        return done()
    yaw, grasp_q, pregrasp_q = chosen

    with log.timed(Stage.PLAN_PREGRASP) as stage:
        with checker.saved_state():
            collision = get_collision_fn(checker, everything, margin=settings.margin)
            plan = plan_joint_motion(robot.configuration(), pregrasp_q, lower=kin.lower, upper=kin.upper,
                                     collision_fn=collision, planner=settings.planner, timeout=settings.plan_timeout,
                                     resolution=settings.resolution)
        stage.report(plan.status, plan.message)
    if not plan.ok:
        return done(yaw)

    robot.set_gripper(robot.profile.gripper_open, teleport=False)
    with log.timed(Stage.PREGRASP) as stage:
        result = execute(robot, time_parameterize(plan.path, robot.profile.max_joint_speed))
        stage.report(result.status, result.message)
    if not result.ok:
        return done(yaw)

    with log.timed(Stage.GRASP_DESCEND) as stage:
        result = run(np.stack([robot.configuration(), grasp_q]))
        stage.report(result.status, result.message)
    if not result.ok:
        return done(yaw)

    with log.timed(Stage.CLOSE):
        robot.set_gripper(robot.profile.gripper_closed, teleport=False)
        robot.world.step(int(settings.close_seconds / robot.world.timestep))

    with log.timed(Stage.GRASP_CHECK) as stage:
        held, message = _felt(robot, target, settings)
        if held:
            robot.grip(target.name, target.body)
            stage.report(OK, message)
        else:
            stage.report(MotionStatus.GRASP_MISSED, message)
    if not held:
        _let_go(robot)
        return done(yaw)

    with log.timed(Stage.LIFT) as stage:
        lifted = solve_ik(kin, top_down_pose(np.array([*target.center, target.tcp_z + grasp.lift_height]), yaw),
                          seeds=[robot.configuration()], settings=settings.ik)
        result = run(np.stack([robot.configuration(), lifted.q if lifted.success else pregrasp_q]))
        stage.report(result.status, result.message)
    if not result.ok:
        return done(yaw)

    with log.timed(Stage.LIFT_CHECK) as stage:
        robot.world.step(int(0.1 / robot.world.timestep))
        held, message = _felt(robot, target, settings)
        stage.report(OK if held else MotionStatus.GRASP_SLIPPED, message)
    if not held:
        _let_go(robot)
        return done(yaw)
    robot.ignore_held_contacts()
    return done(yaw)


def _let_go(robot: Robot) -> None:
    """Open the hand and let the object be (after a failed check)."""
    robot.release()
    robot.set_gripper(robot.profile.gripper_open, teleport=False)
    robot.world.step(int(0.3 / robot.world.timestep))
