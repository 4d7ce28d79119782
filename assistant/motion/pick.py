"""Pick an object from the table top-down: approach, close, lift, with the grasp felt before moving on.

`pick` runs these stages (`assistant.stages.Stage`), each recording a `StageOutcome`, and stops at
the first that fails:

1. `grasp_ik`       top-down grasp pose (`GraspTarget`, chosen from the perceived object) and the
                    pre-grasp pose above it; the first yaw (best first: the fingers clear of the
                    perceived neighbours) whose pre-grasp pose is collision-free and whose descent
                    is free of everything but the object itself wins; when none is, the other IK
                    branches of each yaw are tried. A failure names, per pose, which link came
                    within the margin of which body (or of which link) at which waypoint;
2. `plan_pregrasp`  OMPL plan from the current configuration to the pre-grasp pose;
3. `pregrasp`       execute it, the fingers opening to `GraspTarget.opening` (the object's width
                    and a margin, not wider than that, so that they come down clear of a neighbour);
4. `grasp_descend`  the straight segment down around the object, slowly (IK waypoints on the line);
5. `close`          the fingers close on it (position control against their force limit);
6. `grasp_check`    the hand feels the grasp: at least two gripper links touch the object (its
                    contacts) and the fingers stopped open, not shut on nothing (their width);
                    the object is then fixed to the tool where the fingers hold it (`Robot.grip`);
7. `lift`           straight up `lift_height`, slowly;
8. `lift_check`     the object followed the hand: the fingers still touch it and stay open.

A failed check opens the hand again and leaves the object where it is (`grasp_missed`,
`grasp_slipped`). A `halt` check (`assistant.motion.execution.HaltCheck`) is polled while the arm
moves: once it is set, the moving stage ends `halted` with the arm holding where it was, and no
further stage runs (an object gripped before stays in the hand; the hand does not open). Collision checks run in the `PlanningScene` when one is given (perceived
knowledge), else against the physics world's bodies; the arm moves in the physics world.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np

from assistant.motion.execution import HaltCheck, execute, time_parameterize
from assistant.motion.grasp import GraspSettings, GraspTarget
from assistant.motion.ik import IKSettings, same_branch, solve_ik, top_down_pose
from assistant.motion.place import collision_robot
from assistant.motion.planning import (
    DEFAULT_PLANNER,
    MotionStatus,
    first_collision,
    get_collision_fn,
    get_extend_fn,
    plan_joint_motion,
    segment_is_free,
    world_obstacles,
)
from assistant.motion.planning_scene import PlanningScene
from assistant.motion.robot import Kinematics, Robot
from assistant.stages import OK, Stage, StageLog, StageOutcome


@dataclass(frozen=True)
class PickSettings:
    grasp: GraspSettings = GraspSettings()
    margin: float = 0.01
    """Clearance the arm keeps from the table and the objects while moving, metres."""
    hand_margin: float = 0.005
    """Clearance the hand keeps from the objects around the one it takes (the pre-grasp pose, the way there and
    the descent), metres: the perceived footprints already reach behind what the camera sees."""
    table_margin: float = 0.003
    """Clearance the fingers keep from the table on the slow, straight descent, metres: a flat object is taken
    with the fingertips just above the table, as a person takes a domino."""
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
    branch_seeds: int = 6
    """Random IK seeds tried for other branches of a grasp pose when every yaw's first branch collides."""
    branch_iterations: int = 60
    """Damped least-squares iterations per seed of that search (a seed that converges does so well within)."""
    max_descent_joint: float = 1.0
    """Largest joint change of the straight descent from the pre-grasp pose, radians (more: another branch)."""
    line_step: float = 0.01
    """The descent and the lift follow the vertical line through IK waypoints this far apart, metres: a straight
    joint-space move between the pre-grasp and the grasp pose swings the TCP sideways by up to 2 cm on the way,
    and the fingers, a few millimetres clear of the object on each side, sweep it away. Where the IK cannot track
    the line (`straight_line` is None), the one joint-space move is taken, its collisions checked as ever."""
    max_step_joint: float = 0.3
    """Largest joint change between two neighbouring waypoints of that line, radians (more: the IK jumped branch)."""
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
    def halted(self) -> bool:
        """A halt stopped the arm during one of the stages (it holds where it was)."""
        return self.status == MotionStatus.HALTED.value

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
         planning: PlanningScene | None = None, halt: HaltCheck | None = None,
         hints: Sequence[np.ndarray] = ()) -> PickOutcome:
    """Pick `target` (see the module docstring); the robot holds it when the outcome succeeds.

    `hints`: configurations the grasp's IK starts from before the usual ones: the arm that put this object down
    (`PlaceOutcome.configuration`), whose branch fitted there, near the edge of its reach or between neighbours.
    """
    log = StageLog()
    kin = robot.kinematics
    grasp = settings.grasp
    checker = collision_robot(robot, planning)
    everything = world_obstacles(checker)
    around = world_obstacles(checker, exclude=(target.name,))  # the fingers go round the object itself

    def done(yaw: float | None = None) -> PickOutcome:
        return PickOutcome(target.name, log.outcomes, yaw)

    def run(path: np.ndarray) -> object:
        return execute(robot, time_parameterize(path, settings.speed), halt=halt)

    with log.timed(Stage.GRASP_IK) as stage:
        with checker.saved_state():
            checker.set_gripper(checker.gripper_for_width(target.opening))  # the fingers as they come down
            chosen, reasons = _grasp_poses(checker, target, settings, everything, around, robot.configuration(),
                                           hints)
        if chosen is None:
            reach = all(r.endswith("out of reach") for r in reasons)
            stage.report(MotionStatus.OUT_OF_REACH if reach else MotionStatus.IN_COLLISION,
                         f"no grasp of the {target.name}: " + _summary(reasons))
    if chosen is None:  # after the block: the stage is logged when it ends
        return done()
    yaw, grasp_q, pregrasp_q, descent = chosen

    with log.timed(Stage.PLAN_PREGRASP) as stage:
        with checker.saved_state():
            collision = get_collision_fn(checker, everything, margin=settings.margin, hand_margin=settings.hand_margin)
            plan = plan_joint_motion(robot.configuration(), pregrasp_q, lower=kin.lower, upper=kin.upper,
                                     collision_fn=collision, planner=settings.planner, timeout=settings.plan_timeout,
                                     resolution=settings.resolution)
        stage.report(plan.status, plan.message)
    if not plan.ok:
        return done(yaw)

    robot.set_gripper(robot.gripper_for_width(target.opening), teleport=False)
    with log.timed(Stage.PREGRASP) as stage:
        result = execute(robot, time_parameterize(plan.path, robot.profile.max_joint_speed), halt=halt)
        stage.report(result.status, result.message)
    if not result.ok:
        return done(yaw)

    with log.timed(Stage.GRASP_DESCEND) as stage:
        result = run(np.vstack([robot.configuration()[None], descent[1:]]))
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
        bottom = np.array([*target.center, target.tcp_z])
        up = straight_line(kin, robot.configuration(), bottom, bottom + [0, 0, grasp.lift_height], yaw, settings)
        result = run(up if up is not None else np.stack([robot.configuration(), pregrasp_q]))
        stage.report(result.status, result.message)
    if not result.ok:
        if result.halted:  # held, on its way up: it stays in the hand, ready to be carried
            robot.ignore_held_contacts()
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


Grasp = tuple[float, np.ndarray, np.ndarray, np.ndarray]
"""A chosen grasp: its yaw, the grasp and pre-grasp configurations, and the straight descent between them."""


def straight_line(kin: Kinematics, start_q: np.ndarray, start: np.ndarray, end: np.ndarray, yaw: float,
                  settings: PickSettings = PickSettings()) -> np.ndarray | None:
    """Joint waypoints (N, dof), from `start_q` (at the top-down TCP pose `start`), that keep the TCP on the
    straight segment to `end` at `yaw`: IK every `line_step` metres, each from the one before; None where one does
    not converge or jumps more than `max_step_joint` (it left the branch)."""
    steps = max(1, math.ceil(float(np.linalg.norm(np.asarray(end) - start)) / settings.line_step))
    one = replace(settings.ik, random_seeds=0)
    line = [np.asarray(start_q, float)]
    for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
        solution = solve_ik(kin, top_down_pose(start + t * (np.asarray(end) - start), yaw), seeds=[line[-1]],
                            settings=one)
        if not solution.success or float(np.max(np.abs(solution.q - line[-1]))) > settings.max_step_joint:
            return None
        line.append(solution.q)
    return np.stack(line)


def _branches(kin: Kinematics, pose: np.ndarray, current: np.ndarray, settings: PickSettings,
              hints: Sequence[np.ndarray] = ()) -> Iterator[np.ndarray]:
    """IK solutions of `pose` in distinct branches: first the one from the usual seeds (`hints`, then the current
    configuration, then the profile's), then one per further seed (the profile's, then `branch_seeds` random ones)
    that lands in a new branch; none when the usual seeds find none."""
    first = solve_ik(kin, pose, seeds=[*hints, current, *kin.seeds], settings=settings.ik)
    if not first.success:  # not from a dozen seeds: out of reach, no other branch is looked for
        return
    found = [first.q]
    yield first.q
    one = replace(settings.ik, random_seeds=0, max_iterations=settings.branch_iterations)
    rng = np.random.default_rng(settings.ik.seed + 1)
    for seed in [*kin.seeds, *(rng.uniform(kin.lower, kin.upper) for _ in range(settings.branch_seeds))]:
        solution = solve_ik(kin, pose, seeds=[seed], settings=one)
        if solution.success and not any(same_branch(solution.q, other) for other in found):
            found.append(solution.q)
            yield solution.q


def _grasp_poses(checker: Robot, target: GraspTarget, settings: PickSettings, everything: list[int],
                 around: list[int], current: np.ndarray,
                 hints: Sequence[np.ndarray] = ()) -> tuple[Grasp | None, list[str]]:
    """The first (yaw, grasp q, pre-grasp q) that is collision-free, and why the others were not.

    Pass one takes each yaw (best first) in the branch its usual IK seeds give. Only when none of
    them is free does pass two try the other IK branches, of the yaws where the arm was in the
    way (a 7-DoF arm reaching close to its own base folds its elbow either way, and one way its
    links meet): where the hand itself came too close to something, the yaw fixes the hand's pose
    whatever the branch. The pre-grasp pose is solved from the grasp pose, and the descent
    between them must be a short joint motion that keeps the TCP on the vertical line (`straight_line`), free of
    everything but the object itself. Moves
    `checker`: call inside its `saved_state()`.
    """
    kin = checker.kinematics
    target = replace(target, yaws=hinted_yaws(target.yaws, [_tcp_yaw(kin, q) for q in hints]))
    grasp = settings.grasp
    margin = settings.margin
    hand = settings.hand_margin
    free = get_collision_fn(checker, everything, margin=margin, hand_margin=hand)
    support = [b for b in (checker.world.floor, checker.world.table) if b >= 0]
    if target.support is not None and target.support in checker.world.objects:  # it stands on that: a table to it
        support.append(checker.world.objects[target.support].body)
    objects = [b for b in around if b not in support]
    near_objects = get_collision_fn(checker, objects, margin=margin, hand_margin=hand)
    near_table = get_collision_fn(checker, support, margin=settings.table_margin, self_collisions=False)

    def free_around(q: np.ndarray) -> bool:  # in collision, on the way down: the table is allowed closer
        return near_objects(q) or near_table(q)

    extend = get_extend_fn(settings.resolution)
    hand_links = {checker.link_name[link] for link in checker.gripper_link_ids | set(checker.gripper)}
    position = np.array([*target.center, target.tcp_z])
    reasons: list[str] = []
    hand_blocked: set[float] = set()

    def check(yaw: float, at: np.ndarray, first_pass: bool) -> Grasp | None:
        label = f"yaw {math.degrees(yaw):.0f}"
        ik = settings.ik if first_pass else replace(settings.ik, random_seeds=0)
        above = solve_ik(kin, top_down_pose(position + [0, 0, grasp.approach_height], yaw), seeds=[at], settings=ik)
        if not above.success:
            reasons.append(f"{label}: pre-grasp pose out of reach")
            return None
        if float(np.max(np.abs(above.q - at))) > settings.max_descent_joint:
            reasons.append(f"{label}: the descent swings a joint by more than {settings.max_descent_joint:.1f} rad")
            return None
        line = straight_line(kin, above.q, position + [0, 0, grasp.approach_height], position, yaw, settings)
        if line is None:  # the IK cannot track the line here (a wrist near its limit): one joint move, as checked
            line = np.stack([above.q, at])
        at = line[-1]
        if free(above.q):
            culprit = first_collision(checker, everything, above.q, margin=margin, hand_margin=hand) or ("?", "")
            where = "pre-grasp pose in collision"
        else:
            waypoints = [at]
            for upper, lower in zip(line[-2::-1], line[:0:-1]):  # from the grasp pose up
                waypoints += extend(lower, upper)
            hit = next((i for i, q in enumerate(waypoints) if free_around(q)), None)
            if hit is None:
                return yaw, at, above.q, line
            culprit = (first_collision(checker, objects, waypoints[hit], margin=margin, hand_margin=hand)
                       or first_collision(checker, support, waypoints[hit], margin=settings.table_margin)
                       or ("?", ""))
            where = ("descent in collision at the grasp pose" if hit == 0 else
                     f"descent in collision at waypoint {hit}/{len(waypoints) - 1}")
        if culprit[0] in hand_links:
            hand_blocked.add(yaw)
        reasons.append(f"{label}: {where} ({culprit[0]} {culprit[1]})")
        return None

    branches = {yaw: _branches(kin, top_down_pose(position, yaw), current, settings, hints) for yaw in target.yaws}
    for yaw in target.yaws:
        at = next(branches[yaw], None)
        if at is None:
            reasons.append(f"yaw {math.degrees(yaw):.0f}: grasp pose out of reach")
            branches.pop(yaw)
        elif (chosen := check(yaw, at, True)) is not None:
            return chosen, reasons
    for yaw in [y for y in target.yaws if y in branches and y not in hand_blocked]:
        for at in branches[yaw]:
            if (chosen := check(yaw, at, False)) is not None:
                return chosen, reasons
            if yaw in hand_blocked:
                break
    return None, reasons


HINT_YAW = math.radians(20.0)
"""A grasp yaw this close to the yaw of the hand that let go of the object is taken as that yaw."""


def hinted_yaws(yaws: Sequence[float], hint_yaws: Sequence[float]) -> tuple[float, ...]:
    """`yaws`, each within `HINT_YAW` of a hint's yaw replaced by it: the yaw of the hand that let go of the object
    there fitted between its neighbours, and the camera's angle of a small top is a few degrees off (at the ends of
    a 20 cm hand, a centimetre)."""
    out = list(yaws)
    for hint in hint_yaws:
        for i, yaw in enumerate(out):
            if abs(math.remainder(yaw - hint, 2 * math.pi)) <= HINT_YAW:
                out[i] = hint
                break
    return tuple(out)


def _tcp_yaw(kin: Kinematics, q: np.ndarray) -> float:
    """The yaw of a top-down TCP at `q` (its x axis about world z, as `top_down_pose` sets it)."""
    rotation = kin.world_T_tcp(q)[:3, :3]
    return float(math.atan2(rotation[1, 0], rotation[0, 0]))


def _summary(reasons: list[str], limit: int = 6) -> str:
    """The distinct reasons, the most frequent first, at most `limit` of them."""
    counts = Counter(r.split(": ", 1)[1] if ": " in r else r for r in reasons)
    parts = [f"{text} (x{n})" if n > 1 else text for text, n in counts.most_common(limit)]
    more = len(counts) - limit
    return "; ".join(parts) + (f"; and {more} more" if more > 0 else "")


def _let_go(robot: Robot) -> None:
    """Open the hand and let the object be (after a failed check)."""
    robot.release()
    robot.set_gripper(robot.profile.gripper_open, teleport=False)
    robot.world.step(int(0.3 / robot.world.timestep))
