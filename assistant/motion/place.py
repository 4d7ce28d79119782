"""Hold an object and place it top-down on a target: the staged place of the user study.

The subject starts in the gripper (`Robot.hold`: a fixed constraint between the tool link and
the object). `place` then runs these stages (`assistant.stages.Stage`), each recording a
`StageOutcome` with its time, and stops at the first that fails:

1. `ik`            top-down place pose (object bottom `release_clearance` above the target) and the
                   approach pose `approach_height` above it, same yaw; the first yaw whose place
                   pose, approach pose and straight descent are collision-free, and where the
                   hand has room to open and go back up (`hand_opens_free`), wins;
2. `plan_approach` OMPL plan from the current configuration to the approach pose; when the planner
                   finds no path, the same place in other IK branches (shoulder, elbow or wrist
                   flipped: `other_branches`) is tried, up to `ik_branches` in all;
3. `check_home`    (when `check_home` is set) a plan from the approach pose back home with the object
                   already resting on the target (`way_home_after`); a place the arm could not leave
                   again is refused while the object is still held and nothing has moved, so the
                   caller can try another spot (a UR5 folded over a spot next to its own base);
4. `approach`      execute the approach plan;
5. `descend`       the straight joint segment down to the place pose, executed slowly;
6. `release`       remove the constraint, open the fingers `release_opening` wide, let the object drop;
7. `retreat`       straight back up to the approach pose (the placed object is not an obstacle yet);
8. `plan_home`     OMPL plan back to the home configuration, past the placed object;
9. `home`          execute it (skipped when there is no plan: the object is placed all the same);
10. `settle`       physics runs until everything rests; the error is measured.

Every collision check (IK poses, plans, the way home) runs in the `PlanningScene` when one is
given (perceived knowledge: obstacles built from the camera's frame, the robot and the held
object exact; `collision_robot`), else against the physics world's exact bodies (oracle
knowledge). The arm always moves in the physics world, which stays the truth.

A `halt` check (`assistant.motion.execution.HaltCheck`) is polled while the arm moves: once it is
set, the moving stage ends `halted`, the arm holding where it was, and the stages after it do not
run: halted on the way there, the object stays in the hand (it is never let go mid-air); halted
on the retreat or the way home, it has been placed and the settle stage still measures it.

`target_xyz` is where the bottom centre of the object should come to rest: (x, y) on the support
surface and z the height of that surface (table top, a box's top, a container's floor).
`yaw_hint` is the yaw the object should end with (radians, world z), or None for any.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from assistant.errors import SimulationError
from assistant.motion.execution import HaltCheck, execute, time_parameterize
from assistant.motion.ik import IKSettings, same_branch, solve_ik, solve_top_down, top_down_pose, top_down_yaws
from assistant.motion.planning import (
    DEFAULT_PLANNER,
    MotionStatus,
    PlanResult,
    get_collision_fn,
    get_extend_fn,
    plan_joint_motion,
    segment_is_free,
    world_obstacles,
)
from assistant.motion.planning_scene import PlanningScene
from assistant.motion.robot import Robot
from assistant.scene.bullet import p
from assistant.scene.world import World
from assistant.stages import OK, Stage, StageLog, StageOutcome

ROUND_SHAPES = ("cylinder", "sphere", "round_container", "bottle")
"""Catalog shapes whose footprint does not depend on yaw."""


class NotHeldError(SimulationError):
    """`place` was asked to place an object that the robot does not hold."""


@dataclass(frozen=True)
class PlaceSettings:
    approach_height: float = 0.10
    """Height of the approach pose above the place pose, metres."""
    release_clearance: float = 0.01
    """Gap between the object's bottom and the target surface at release, metres."""
    min_tcp_height: float = 0.03
    """Lowest TCP height above the target surface at release (the fingertips must clear it), metres."""
    drop_heights: tuple[float, ...] = (0.0, 0.03, 0.06, 0.09)
    """Extra release heights tried in turn when the hand collides lower down, metres."""
    margin: float = 0.01
    """Clearance the arm keeps from the table and the objects while moving, metres."""
    held_margin: float = 0.004
    """Clearance the held object keeps, metres (smaller: it must go close to its target)."""
    planner: str = DEFAULT_PLANNER
    plan_timeout: float = 2.0
    resolution: float = 0.02
    """Joint step between collision checks, radians."""
    descend_speed: float = 0.4
    """Joint speed limit of the descent and the retreat, rad/s."""
    max_descent_joint: float = 1.0
    """Largest joint change between the approach and the place pose, radians, as a pick's
    (`PickSettings.max_descent_joint`): more is another IK branch, whose joint-space "descent" does not keep the
    hand upright above the target, and which a pick of the placed object could not reverse."""
    max_yaws: int = 4
    """How many IK solutions (yaws) are checked for collisions before giving up."""
    ik_branches: int = 3
    """IK branches planned to, in all, when the planner finds no path to the first (`other_branches`)."""
    settle_seconds: float = 2.0
    check_home: bool = True
    """Plan the way home past the placed object before moving (`way_home_after`)."""
    try_branches: bool = True
    """When every yaw of the local IK branch collides, try the place in the other IK branches (`place_poses`)."""
    release_open_margin: float = 0.015
    """The fingers open this much wider than the held object on each side to let go of it, as a pick's open to take
    it (`GraspSettings.open_margin`), metres."""
    hand_margin: float = 0.005
    """Clearance the hand (the gripper's links) keeps from the objects, metres, as a pick's
    (`PickSettings.hand_margin`): the arm a pick lifted close to a tall neighbour can carry the object away, the
    hand that puts an object down has room to open and take it again (`hand_opens_free`), and letting go does not
    push a neighbour."""
    repick_slack: float = 0.005
    """How much farther the opened hand and the arm keep from the objects around at the pose that would take the
    object again (`hand_opens_free`), metres: the object lands a few millimetres from where it was let go, and the
    camera sees it and its neighbours a few millimetres off."""
    ik: IKSettings = IKSettings()


@dataclass(frozen=True)
class PlaceOutcome:
    object_name: str
    target: tuple[float, float, float]
    stages: tuple[StageOutcome, ...]
    final_position: tuple[float, float, float] | None = None
    """Bottom centre of the object's box after settling."""
    error: float = math.nan
    """Horizontal distance between the resting object's bottom centre and the target, metres."""
    yaw: float = math.nan
    """TCP yaw used for the place."""
    configuration: np.ndarray | None = None
    """The arm at the release (its IK branch and yaw): where a hand that takes the object again starts its search."""

    @property
    def status(self) -> MotionStatus:
        """The first stage that did not succeed, else OK."""
        return next((MotionStatus(s.status) for s in self.stages if not s.ok), MotionStatus.OK)

    @property
    def success(self) -> bool:
        return self.status is MotionStatus.OK

    @property
    def seconds(self) -> float:
        return float(sum(s.seconds for s in self.stages))

    @property
    def refused_for_the_way_home(self) -> bool:
        """The place was refused before the arm moved: no way home past the placed object."""
        last = self.stages[-1] if self.stages else None
        return last is not None and last.stage is Stage.CHECK_HOME and not last.ok

    def stage(self, stage: Stage) -> StageOutcome | None:
        return next((s for s in self.stages if s.stage == stage), None)

    def to_json(self) -> dict:
        return {"object": self.object_name, "target": list(self.target), "status": self.status.value,
                "success": self.success, "error": None if math.isnan(self.error) else round(self.error, 4),
                "final_position": None if self.final_position is None else [round(v, 4) for v in self.final_position],
                "stages": [s.to_json() for s in self.stages], "seconds": round(self.seconds, 4)}


@dataclass(frozen=True)
class PlacePoses:
    """The joint configurations of one place: chosen by `place_poses`."""

    place: np.ndarray
    approach: np.ndarray
    yaw: float
    tcp: np.ndarray
    """The TCP position of the place pose (world)."""


def _gripper_contacts(robot: Robot, body: int, enabled: bool) -> None:
    """Switch contacts between the gripper links and one object on or off."""
    for link in robot.gripper_link_ids | {robot.tool_link}:
        p.setCollisionFilterPair(robot.body, body, link, -1, int(enabled), physicsClientId=robot.client)


def place_tcp_position(robot: Robot, target_xyz: np.ndarray, clearance: float, min_tcp_height: float = 0.0) -> np.ndarray:
    """TCP position that puts the held object's bottom centre `clearance` above `target_xyz`.

    A flat object (a domino) is held at its middle, so the fingertips would reach the surface;
    the TCP then stays `min_tcp_height` above the surface and the object drops the difference.
    """
    held = robot.held
    ez = robot.world.objects[held.name].extents[2]
    hang = held.tcp_T_object[2, 3]  # object centre below the TCP along the TCP z (down)
    height = max(ez / 2 + clearance + hang, min_tcp_height)
    return np.asarray(target_xyz, float) + np.array([0.0, 0.0, height])


def candidate_yaws(robot: Robot, yaw_hint: float | None) -> list[float]:
    """TCP yaws for the held object: its footprint fixes them up to the object's symmetry."""
    held = robot.held
    handle = robot.world.objects[held.name]
    if yaw_hint is None or handle.otype.shape in ROUND_SHAPES:
        return top_down_yaws(count=4)
    ex, ey, _ = handle.extents
    return top_down_yaws(yaw_hint, held.yaw_offset, square=abs(ex - ey) < 0.005)


def place_poses(robot: Robot, target_xyz: np.ndarray, yaw_hint: float | None, settings: PlaceSettings,
                obstacles: list[int]) -> tuple[PlacePoses | None, MotionStatus, str]:
    """Collision-free place and approach configurations for the held object, best yaw first.

    Local IK from the current configuration settles in one branch per yaw; when every yaw of it
    collides (a UR5's upper arm, elbow up, over a bottle by its base), the same release in the
    other IK branches (`branch_solutions`) is tried before anything else. When every yaw collides
    at the usual release height (the hand hits the walls of a deep container, say), the release is
    tried higher up (`settings.drop_heights`): the object then drops the extra height, as a person
    drops a small thing into a basket. A higher release is only taken where the held object
    itself is clear at the height it lands on (`lands_clear`): where the object does not fit (a
    cube's corner over a bowl's wall), dropping it from higher lands it on what it would hit,
    tilted. A yaw whose hand or held object meets the scene at the release itself (`blocked_at_target`) is
    not searched in the other branches: the hand hangs from the TCP the same way in all of them.
    """
    kin = robot.kinematics
    extend = get_extend_fn(settings.resolution)
    collision = get_collision_fn(robot, obstacles, margin=settings.margin, held_margin=settings.held_margin,
                                 hand_margin=settings.hand_margin)
    current = robot.configuration()
    yaws = candidate_yaws(robot, yaw_hint)
    reasons = []

    def checked(q: np.ndarray, yaw: float, tcp: np.ndarray, drop: float) -> PlacePoses | None:
        approach_pose = top_down_pose(tcp + np.array([0, 0, settings.approach_height]), yaw)
        approach = solve_ik(kin, approach_pose, seeds=[q], settings=settings.ik)
        if not approach.success:
            reasons.append("approach out of reach")
            return None
        if float(np.max(np.abs(approach.q - q))) > settings.max_descent_joint:
            reasons.append(f"the descent swings a joint by more than {settings.max_descent_joint:.1f} rad")
            return None
        if collision(q):
            reasons.append("place pose in collision")
            return None
        if drop > 0 and not lands_clear(robot, q, drop, obstacles, settings.held_margin):
            reasons.append("the held object does not fit where it would land")
            return None
        if not segment_is_free(approach.q, q, extend, collision):
            reasons.append("descent in collision")
            return None
        if not hand_opens_free(robot, q, approach.q, tcp, yaw, drop, obstacles, settings):
            reasons.append("no room to open the hand")
            return None
        return PlacePoses(q, approach.q, yaw, tcp)

    for drop in settings.drop_heights:
        tcp = place_tcp_position(robot, target_xyz, settings.release_clearance + drop, settings.min_tcp_height + drop)
        solutions = solve_top_down(kin, tcp, yaws, prefer=current, settings=settings.ik)
        if not solutions:
            reasons.append("place pose out of reach")
            continue
        for solution in solutions[:settings.max_yaws]:
            poses = checked(solution.q, solution.yaw, tcp, drop)
            if poses is not None:
                return poses, MotionStatus.OK, ""
        if not settings.try_branches:
            continue
        # the hand and the held object hang from the TCP as in every other branch: a yaw where they meet the scene
        # here is not searched again in the others (a hand too wide for a bowl at this spot is so in all of them)
        blocked = {s.yaw for s in solutions if blocked_at_target(robot, s.q, obstacles, settings)}
        tried = [solution.q for solution in solutions]
        for yaw, q in branch_solutions(robot, tcp, [y for y in yaws if y not in blocked], settings, tried, current):
            poses = checked(q, yaw, tcp, drop)
            if poses is not None:
                return poses, MotionStatus.OK, ""
    if all(r.endswith("out of reach") for r in reasons):
        return None, MotionStatus.OUT_OF_REACH, f"no top-down IK solution above {np.round(target_xyz, 3).tolist()}"
    return None, MotionStatus.IN_COLLISION, "; ".join(sorted(set(reasons)))


IK_SLACK = 0.001
"""Metres: two IK solutions of one TCP pose (each within the IK tolerances of it) put the hand this close to each other
at most, so a hand nearer the scene than its margin less this at one of them is within its margin at every one."""


def wrist_links(robot: Robot) -> list[int]:
    """The links with a collision shape that no arm joint moves relative to the TCP: the last arm joint's link and all
    beyond it (the hand, its fingers set by the gripper alone)."""
    last = robot.arm[-1]

    def below_last(link: int) -> bool:
        while link != -1:
            if link == last:
                return True
            link = robot.link_parent[link]
        return False

    return [link for link in robot.moving_links() if below_last(link) and robot.has_collision_shape(link)]


def blocked_at_target(robot: Robot, q: np.ndarray, obstacles: list[int], settings: PlaceSettings) -> bool:
    """Does the hand or the held object meet the scene at the place pose `q` in every IK branch of its TCP pose?

    The checks of the place pose's collision test (`get_collision_fn` as `place_poses` makes it) that the arm's
    branch does not change: the wrist and hand links (`wrist_links`) against the obstacles with their margins, the
    held object with `held_margin`, each less `IK_SLACK`. True means every configuration of this TCP pose collides, so
    no branch search can help; False says nothing about the other branches. A probe: it moves the robot.
    """
    robot.set_configuration(q)
    margins = {link: (settings.hand_margin if link in robot.gripper_link_ids else settings.margin) - IK_SLACK
               for link in wrist_links(robot)}
    widest = max(margins.values(), default=0.0)
    for obstacle in obstacles:
        for point in p.getClosestPoints(robot.body, obstacle, widest, physicsClientId=robot.client):
            if point[3] in margins and point[8] <= margins[point[3]]:
                return True
    held = robot.held
    return held is not None and any(
        p.getClosestPoints(held.body, obstacle, settings.held_margin - IK_SLACK, physicsClientId=robot.client)
        for obstacle in obstacles)


def branch_solutions(robot: Robot, tcp: np.ndarray, yaws: list[float], settings: PlaceSettings,
                     tried: list[np.ndarray], current: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """Top-down IK solutions (yaw, q) at `tcp` in IK branches other than those of `tried`, nearest `current` first.

    Each profile seed and random seed converges to its own branch; two solutions are the same
    branch when the first three joints agree within 0.5 rad (`same_branch`). One solution per yaw
    and branch.
    """
    kin = robot.kinematics
    rng = np.random.default_rng(settings.ik.seed)
    seeds = [*kin.seeds, *(rng.uniform(kin.lower, kin.upper) for _ in range(settings.ik.random_seeds))]
    one_seed = replace(settings.ik, random_seeds=0)
    found: list[tuple[float, np.ndarray]] = []
    for yaw in yaws:
        for seed in seeds:
            solution = solve_ik(kin, top_down_pose(tcp, yaw), seeds=[seed], settings=one_seed)
            if (not solution.success or any(same_branch(solution.q, other) for other in tried)
                    or any(y == yaw and same_branch(solution.q, q) for y, q in found)):
                continue
            found.append((yaw, solution.q))
    return sorted(found, key=lambda item: float(np.linalg.norm(item[1] - current)))


def release_opening(robot: Robot, settings: PlaceSettings) -> float:
    """How wide the fingers open to let go of the held object: its width and `release_open_margin` each side, at
    most the gripper's widest (no wider than they must, as a pick's: a neighbour close by stays untouched)."""
    return min(robot.profile.gripper_max_width, robot.held.across_fingers + 2 * settings.release_open_margin)


def hand_opens_free(robot: Robot, q: np.ndarray, approach: np.ndarray, tcp: np.ndarray, yaw: float, drop: float,
                    obstacles: list[int], settings: PlaceSettings) -> bool:
    """Can the hand let go here and take the object again? Opened to `release_opening`, at the pose that holds the
    object once it rests (the TCP `release_clearance` below the place pose `q`) and on the straight way up from
    there to `approach`, it keeps `hand_margin` (the hand) or `margin` (the arm), and `repick_slack` more, from
    every obstacle but the table: what a pick of the placed object asks of the same yaw, with room for where it
    lands and is seen (the table's clearance is the pick's own). The arm gets the slack too: a wrist that cleared a
    tall bottle by exactly its margin at the release does not at a grasp a few millimetres off. A release `drop`
    higher up (into a deep container) is only asked to let go, with `hand_margin`: from `q` up.

    A probe: call inside `robot.saved_state()` (the fingers are set by joint resets only, no motor targets, so
    that a probe on the physics robot itself never opens its hand).
    """
    start = q
    if drop == 0.0:  # a drop (into a deep container) takes nothing out again: only letting go is asked of it
        low = solve_ik(robot.kinematics, top_down_pose(tcp - np.array([0.0, 0.0, settings.release_clearance]), yaw),
                       seeds=[q], settings=settings.ik)
        if not low.success or float(np.max(np.abs(low.q - q))) > 0.5:
            return False
        start = low.q
    fingers = robot.gripper_for_width(release_opening(robot, settings))
    hand = robot.gripper_link_ids | set(robot.gripper)
    margins = {link: settings.hand_margin if link in hand else settings.margin for link in robot.moving_links()}
    taking = {link: margin + settings.repick_slack for link, margin in margins.items()}
    table = {b for b in (robot.world.floor, robot.world.table) if b >= 0}
    around = [b for b in obstacles if b not in table]
    for joint, value in zip(robot.gripper, fingers):
        p.resetJointState(robot.body, joint, float(value), physicsClientId=robot.client)
    asked = taking if drop == 0.0 else margins
    widest = max(asked.values())
    for waypoint in [start, *get_extend_fn(settings.resolution)(start, approach)]:
        robot.set_configuration(waypoint)
        for obstacle in around:
            for point in p.getClosestPoints(robot.body, obstacle, widest, physicsClientId=robot.client):
                if point[3] in asked and point[8] <= asked[point[3]]:
                    return False
    return True


def lands_clear(robot: Robot, q: np.ndarray, drop: float, obstacles: list[int], margin: float) -> bool:
    """Is the held object, released at `q`, clear of `obstacles` (within `margin`) once it has fallen `drop`?

    A probe: the held object is moved straight down by `drop` from where `q` holds it and put back
    by the next `set_configuration`; the fall itself is the release stage's.
    """
    held = robot.held
    robot.set_configuration(q)
    position, orientation = p.getBasePositionAndOrientation(held.body, physicsClientId=robot.client)
    p.resetBasePositionAndOrientation(held.body, (position[0], position[1], position[2] - drop), orientation,
                                      physicsClientId=robot.client)
    try:
        return not any(p.getClosestPoints(held.body, obstacle, margin, physicsClientId=robot.client)
                       for obstacle in obstacles)
    finally:
        robot.set_configuration(q)


def other_branches(robot: Robot, poses: PlacePoses, yaw_hint: float | None, settings: PlaceSettings,
                   obstacles: list[int]) -> list[PlacePoses]:
    """Collision-free place poses for the same TCP position in other IK branches than `poses`, nearest first.

    `place_poses` runs local IK from the current configuration, which settles in one branch per
    yaw; when the planner cannot reach it (a UR5 asked to swing its shoulder half a turn round
    past the table: `tests/test_motion_ur5_branches.py`), another branch often can. Each profile
    seed and random seed converges to its own branch; two solutions are the same branch when the
    first three joints agree within 0.5 rad.
    """
    kin = robot.kinematics
    current = robot.configuration()  # before the collision checks move the robot
    extend = get_extend_fn(settings.resolution)
    collision = get_collision_fn(robot, obstacles, margin=settings.margin, held_margin=settings.held_margin,
                                 hand_margin=settings.hand_margin)
    rng = np.random.default_rng(settings.ik.seed)
    seeds = [*kin.seeds, *(rng.uniform(kin.lower, kin.upper) for _ in range(settings.ik.random_seeds))]
    one_seed = replace(settings.ik, random_seeds=0)
    found = [poses]
    for yaw in candidate_yaws(robot, yaw_hint):
        for seed in seeds:
            solution = solve_ik(kin, top_down_pose(poses.tcp, yaw), seeds=[seed], settings=one_seed)
            if not solution.success or any(same_branch(solution.q, other.place) for other in found):
                continue
            approach = solve_ik(kin, top_down_pose(poses.tcp + np.array([0, 0, settings.approach_height]), yaw),
                                seeds=[solution.q], settings=one_seed)
            if (not approach.success or float(np.max(np.abs(approach.q - solution.q))) > settings.max_descent_joint
                    or collision(solution.q) or collision(approach.q)
                    or not segment_is_free(approach.q, solution.q, extend, collision)):
                continue
            found.append(PlacePoses(solution.q, approach.q, yaw, poses.tcp))
    return sorted(found[1:], key=lambda other: float(np.linalg.norm(other.approach - current)))


def way_home_after(robot: Robot, poses: PlacePoses, target_xyz: np.ndarray, settings: PlaceSettings) -> PlanResult:
    """A plan from the approach pose back home, with the held object already resting on the target.

    A probe: the object is put where the release at `poses.place` leaves it, lowered onto the
    target surface, and is then an obstacle like any other; nothing moves for real, and the robot
    still holds the object afterwards.
    """
    kin = robot.kinematics
    name = robot.held.name
    ez = robot.world.objects[name].extents[2]
    with robot.released_at(poses.place) as body:
        (x, y, _), quaternion = p.getBasePositionAndOrientation(body, physicsClientId=robot.client)
        p.resetBasePositionAndOrientation(body, (x, y, float(target_xyz[2]) + ez / 2), quaternion,
                                          physicsClientId=robot.client)
        collision = get_collision_fn(robot, world_obstacles(robot), margin=settings.margin,
                                     hand_margin=settings.hand_margin)
        return plan_joint_motion(poses.approach, kin.home, lower=kin.lower, upper=kin.upper, collision_fn=collision,
                                 planner=settings.planner, timeout=settings.plan_timeout,
                                 resolution=settings.resolution)


def collision_robot(robot: Robot, planning: PlanningScene | None) -> Robot:
    """The robot whose links collision checks move: the planning scene's copy, synced to `robot`, or `robot`."""
    if planning is None:
        return robot
    planning.sync(robot.configuration())
    return planning.robot


def place(world: World, robot: Robot, object_name: str, target_xyz, yaw_hint: float | None = None,
          settings: PlaceSettings = PlaceSettings(), planning: PlanningScene | None = None,
          halt: HaltCheck | None = None) -> PlaceOutcome:
    """Place the held `object_name` with its bottom centre on `target_xyz`; the stages are the module docstring's.

    Collisions are checked in `planning` (the perceived planning scene) when given, else against
    the physics world's exact bodies (the oracle's knowledge); the arm moves in `world` either way.
    """
    if robot.world is not world:
        raise SimulationError("the robot stands in another world")
    if robot.held is None or robot.held.name != object_name:
        holding = "nothing" if robot.held is None else f"the {robot.held.name}"
        raise NotHeldError(f"the robot holds {holding}, not the {object_name}; hold it first (Robot.hold)")
    target = tuple(float(v) for v in target_xyz)
    log = StageLog()
    checker = collision_robot(robot, planning)
    obstacles = world_obstacles(checker)

    def stopped(yaw: float = math.nan) -> PlaceOutcome:
        return PlaceOutcome(object_name, target, log.outcomes, yaw=yaw)

    with log.timed(Stage.IK) as stage, checker.saved_state():
        poses, status, message = place_poses(checker, np.array(target), yaw_hint, settings, obstacles)
        stage.report(status, message)
    if poses is None:
        return stopped()
    with log.timed(Stage.PLAN_APPROACH) as stage:
        poses, plan, branches = plan_approach(robot, checker, poses, yaw_hint, settings, obstacles)
        stage.report(plan.status, plan.message if branches == 1 else f"{plan.message} (IK branches tried: {branches})")
    if not plan.ok:
        return stopped(poses.yaw)
    if settings.check_home:
        with log.timed(Stage.CHECK_HOME) as stage:
            back = way_home_after(checker, poses, np.array(target), settings)
            stage.report(back.status, "" if back.ok else f"no way home past the placed {object_name}: {back.message}")
        if not back.ok:
            return stopped(poses.yaw)
    _move(log, Stage.APPROACH, robot, plan.path, robot.profile.max_joint_speed, halt)
    if not log.failed:
        _move(log, Stage.DESCEND, robot, np.stack([robot.configuration(), poses.place]), settings.descend_speed, halt)
    if log.failed:
        return stopped(poses.yaw)

    with log.timed(Stage.RELEASE):
        released_body = _release(world, robot, planning, release_opening(robot, settings), target[2])
    try:  # the placed object may touch the open fingers: it is no obstacle for the retreat
        _move(log, Stage.RETREAT, robot, np.stack([robot.configuration(), poses.approach]), settings.descend_speed,
              halt)
    finally:
        _gripper_contacts(robot, released_body, enabled=True)
    halted = log.outcomes[-1].status == MotionStatus.HALTED.value
    if log.failed and not halted:
        return stopped(poses.yaw)

    if not halted:
        with log.timed(Stage.PLAN_HOME) as stage:
            home = plan_home(robot, planning, settings)
            stage.report(home.status, home.message)
        if home.ok:
            _move(log, Stage.HOME, robot, home.path, robot.profile.max_joint_speed, halt)
    with log.timed(Stage.SETTLE) as stage:
        settled = world.settle(max_seconds=settings.settle_seconds).settled
        stage.report(OK, "" if settled else "objects still moving")
        position, rotation = world.pose(object_name)  # measured after the place: where the object came to rest
        bottom = position - rotation @ np.array([0.0, 0.0, world.objects[object_name].extents[2] / 2])
    error = float(np.hypot(bottom[0] - target[0], bottom[1] - target[1]))
    return PlaceOutcome(object_name, target, log.outcomes, tuple(float(v) for v in bottom), error, poses.yaw,
                        poses.place)


def plan_approach(robot: Robot, checker: Robot, poses: PlacePoses, yaw_hint: float | None, settings: PlaceSettings,
                  obstacles: list[int]) -> tuple[PlacePoses, PlanResult, int]:
    """An OMPL plan from the current configuration to the approach pose of `poses`, or of the same place in
    another IK branch when the planner finds no path to it (`other_branches`, straight segments first).

    Returns the poses planned to, the plan (the last one tried when none was found) and how many
    branches were tried. Collisions are checked with `checker` (`collision_robot`).
    """
    kin = robot.kinematics
    with checker.saved_state():
        start = robot.configuration()
        collision = get_collision_fn(checker, obstacles, margin=settings.margin, held_margin=settings.held_margin,
                                 hand_margin=settings.hand_margin)

        def plan_to(goal: np.ndarray) -> PlanResult:
            return plan_joint_motion(start, goal, lower=kin.lower, upper=kin.upper, collision_fn=collision,
                                     planner=settings.planner, timeout=settings.plan_timeout,
                                     resolution=settings.resolution)

        plan, branches = plan_to(poses.approach), 1
        if plan.status is MotionStatus.NO_PATH and settings.ik_branches > 1:
            checker.set_configuration(start)  # the planner's collision checks moved it
            others = other_branches(checker, poses, yaw_hint, settings, obstacles)
            extend = get_extend_fn(settings.resolution)
            others.sort(key=lambda other: not segment_is_free(start, other.approach, extend, collision))  # straight first
            for other in others[:settings.ik_branches - 1]:
                branches += 1
                other_plan = plan_to(other.approach)
                if other_plan.ok:
                    return other, other_plan, branches
    return poses, plan, branches


def plan_home(robot: Robot, planning: PlanningScene | None, settings: PlaceSettings) -> PlanResult:
    """An OMPL plan from the current configuration home, the placed object an obstacle (checked as `place` checks)."""
    kin = robot.kinematics
    checker = collision_robot(robot, planning)
    with checker.saved_state():
        collision = get_collision_fn(checker, world_obstacles(checker), margin=settings.margin,
                                     hand_margin=settings.hand_margin)
        return plan_joint_motion(robot.configuration(), kin.home, lower=kin.lower, upper=kin.upper,
                                 collision_fn=collision, planner=settings.planner, timeout=settings.plan_timeout,
                                 resolution=settings.resolution)


def _move(log: StageLog, stage: Stage, robot: Robot, path: np.ndarray, speed: float,
          halt: HaltCheck | None = None) -> None:
    """Execute `path` at joint speed `speed` in the physics world, timed as `stage`."""
    with log.timed(stage) as report:
        result = execute(robot, time_parameterize(path, speed), halt=halt)
        report.report(result.status, result.message)


def _release(world: World, robot: Robot, planning: PlanningScene | None, opening: float, surface_z: float) -> int:
    """Let go of the held object and open the hand `opening` wide (`release_opening`); returns the object's body.

    The planning scene's copy is lowered onto the target surface (`surface_z`), where the object drops.

    An object as wide as the open hand still touches the fingers, and friction would carry it
    back up with them: the fingers let go of it (no contacts) until the caller switches them
    back on after the retreat.
    """
    released_body = robot.held.body
    robot.release()
    if planning is not None:  # the planning scene's copy stays, on the target surface: an obstacle from now on
        planning.release(robot.configuration(), rests_on=surface_z)
    _gripper_contacts(robot, released_body, enabled=False)
    robot.set_gripper(robot.gripper_for_width(opening), teleport=False)
    world.step(int(0.3 / world.timestep))
    return released_body
