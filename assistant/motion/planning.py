"""Joint-space motion planning: small composable callables, OMPL behind one function.

The callables follow pybullet-planning's split and unit-test without OMPL:

- `get_sample_fn(lower, upper, rng)`       -> `sample() -> q`
- `get_distance_fn(weights)`                -> `distance(q1, q2) -> float`
- `get_extend_fn(resolution)`               -> `extend(q1, q2) -> iterator of q` (q1 excluded, q2 included)
- `get_collision_fn(robot, obstacles, ...)` -> `collision(q) -> bool` (True = in collision)

`plan_joint_motion` wires them into OMPL (RRTConnect unless another planner is named): the
collision callable is the state validity checker, `resolution` the motion-check step; the
solution is simplified by OMPL and checked once more with `extend` + `collision`.
`plan_motion(robot, goal)` is the one-call form: the robot's limits, the world's obstacles, and
the robot put back as it was afterwards.

Collision semantics: the moving arm links (and a held object) must stay `margin` away from the
table, the floor and every scene object; link pairs of the robot itself must not touch, except
pairs that are adjacent in the kinematic tree, listed in the robot's SRDF as never/always in
contact, or already touching at the home configuration (the rule MoveIt's setup assistant uses).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from assistant.motion.robot import Robot
from assistant.scene.bullet import p

Configuration = np.ndarray
SampleFn = Callable[[], Configuration]
DistanceFn = Callable[[Configuration, Configuration], float]
ExtendFn = Callable[[Configuration, Configuration], Iterator[Configuration]]
CollisionFn = Callable[[Configuration], bool]

DEFAULT_PLANNER = "RRTConnect"
PLANNERS = ("RRTConnect", "RRT", "RRTstar", "PRM", "KPIECE1", "BKPIECE1", "LBKPIECE1", "BITstar", "InformedRRTstar")
"""OMPL geometric planners that `plan_joint_motion` accepts by name."""


class MotionStatus(str, Enum):
    """Outcome of one motion stage (IK, planning, execution)."""

    OK = "ok"
    OUT_OF_REACH = "out_of_reach"
    """No IK solution inside the joint limits."""
    IN_COLLISION = "in_collision"
    """The start or the goal configuration collides."""
    NO_PATH = "no_path"
    """The planner found no collision-free path in its time budget."""
    EXECUTION_FAILED = "execution_failed"
    """The simulated arm did not follow the trajectory (blocked, or did not arrive)."""
    GRASP_MISSED = "grasp_missed"
    """The fingers closed without holding the object between them (felt by the finger contacts and width)."""
    GRASP_SLIPPED = "grasp_slipped"
    """The object was held when the fingers closed but not after the lift (it did not follow the hand)."""
    HALTED = "halted"
    """Asked to stop while moving ("stop" heard during the motion): the arm holds where it was (`execute`)."""


@dataclass(frozen=True)
class PlanResult:
    status: MotionStatus
    path: np.ndarray | None
    """(N, dof) waypoints from start to goal when OK."""
    seconds: float
    planner: str
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.OK


# -- the callables --------------------------------------------------------------------------------
def get_sample_fn(lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator) -> SampleFn:
    """Uniform samples inside [lower, upper]."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)

    def sample() -> Configuration:
        return rng.uniform(lower, upper)

    return sample


def get_distance_fn(weights: np.ndarray | None = None) -> DistanceFn:
    """Weighted Euclidean joint-space distance (unit weights by default)."""

    def distance(q1: Configuration, q2: Configuration) -> float:
        delta = np.asarray(q2, float) - np.asarray(q1, float)
        if weights is not None:
            delta = delta * weights
        return float(np.linalg.norm(delta))

    return distance


def get_extend_fn(resolution: float = 0.02) -> ExtendFn:
    """Straight-line interpolation with no joint moving more than `resolution` per step."""

    def extend(q1: Configuration, q2: Configuration) -> Iterator[Configuration]:
        q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
        steps = max(1, int(math.ceil(float(np.max(np.abs(q2 - q1))) / resolution)))
        for i in range(1, steps + 1):
            yield q1 + (q2 - q1) * (i / steps)

    return extend


def segment_is_free(q1: Configuration, q2: Configuration, extend_fn: ExtendFn, collision_fn: CollisionFn) -> bool:
    return not any(collision_fn(q) for q in extend_fn(q1, q2))


def path_is_free(path: np.ndarray, extend_fn: ExtendFn, collision_fn: CollisionFn) -> bool:
    if collision_fn(path[0]):
        return False
    return all(segment_is_free(a, b, extend_fn, collision_fn) for a, b in zip(path[:-1], path[1:]))


def self_collision_pairs(robot: Robot, margin: float = 0.0) -> list[tuple[int, int]]:
    """Link pairs of the robot that the checker tests against each other (see the module docstring)."""
    shaped = [link for link in [-1, *robot.link_parent] if robot.has_collision_shape(link)]
    moving = set(robot.moving_links())

    def parent_group(group: int) -> int:
        return -2 if group == -1 else robot.rigid_group(robot.link_parent[group])

    pairs = []
    for i, a in enumerate(shaped):
        for b in shaped[i + 1:]:
            if a not in moving and b not in moving:
                continue
            ga, gb = robot.rigid_group(a), robot.rigid_group(b)
            if ga == gb or parent_group(ga) == gb or parent_group(gb) == ga:
                continue
            if frozenset((robot.link_name[a], robot.link_name[b])) in robot.disabled_pairs:
                continue
            pairs.append((a, b))
    with robot.saved_state():
        robot.set_configuration(robot.kinematics.home)
        touching = {pair for pair in pairs
                    if p.getClosestPoints(robot.body, robot.body, margin, linkIndexA=pair[0], linkIndexB=pair[1],
                                          physicsClientId=robot.client)}
    return [pair for pair in pairs if pair not in touching]


def world_obstacles(robot: Robot, exclude: Sequence[str] = ()) -> list[int]:
    """Bodies the arm must not touch: the floor, the table and every object except the held one."""
    held = robot.held.name if robot.held is not None else None
    bodies = [body for body in (robot.world.floor, robot.world.table) if body >= 0]
    bodies += [h.body for name, h in robot.world.objects.items() if name != held and name not in exclude]
    return bodies


def get_collision_fn(robot: Robot, obstacles: Sequence[int], *, margin: float = 0.01, held_margin: float = 0.005,
                     self_collisions: bool = True, self_margin: float = 0.0,
                     hand_margin: float | None = None) -> CollisionFn:
    """`collision(q)`: does configuration q collide? It moves the robot: call it inside `robot.saved_state()`.

    `hand_margin`: the gripper links' own margin (default: `margin`), for a hand that comes down
    slowly between objects to take one.

    The held object (as held when this is called) is checked against the obstacles with
    `held_margin` and against the arm links that do not hold it.
    """
    client, body = robot.client, robot.body
    moving = [link for link in robot.moving_links() if robot.has_collision_shape(link)]
    pairs = self_collision_pairs(robot, self_margin) if self_collisions else []
    held = robot.held
    not_holding = [link for link in [-1, *robot.link_parent]
                   if link not in robot.gripper_link_ids and robot.has_collision_shape(link)]
    obstacles = list(obstacles)
    margins = {link: (hand_margin if hand_margin is not None and link in robot.gripper_link_ids else margin)
               for link in moving}
    widest = max(margins.values(), default=margin)

    def collision(q: Configuration) -> bool:
        robot.set_configuration(q)
        for obstacle in obstacles:  # one query per obstacle for all links (the same answer as one per link, faster)
            for point in p.getClosestPoints(body, obstacle, widest, physicsClientId=client):
                if point[3] in margins and point[8] <= margins[point[3]]:
                    return True
        for a, b in pairs:
            if p.getClosestPoints(body, body, self_margin, linkIndexA=a, linkIndexB=b, physicsClientId=client):
                return True
        if held is not None:
            for obstacle in obstacles:
                if p.getClosestPoints(held.body, obstacle, held_margin, physicsClientId=client):
                    return True
            for link in not_holding:
                if p.getClosestPoints(held.body, body, held_margin, linkIndexB=link, physicsClientId=client):
                    return True
        return False

    return collision


def first_collision(robot: Robot, obstacles: Sequence[int], q: Configuration, *, margin: float = 0.01,
                    held_margin: float = 0.005, self_margin: float = 0.0,
                    hand_margin: float | None = None) -> tuple[str, str] | None:
    """What `get_collision_fn` with these settings finds at q: (the robot link, or "held", and what it meets, in
    words: "within 1.0 cm of the box", "touches panda_link5"); None when nothing. For failure messages and
    choices after a failure: it moves the robot, call it inside `robot.saved_state()`."""
    client, body = robot.client, robot.body
    names = {handle.body: f"the {name}" for name, handle in robot.world.objects.items()}
    names.update({robot.world.floor: "the floor", robot.world.table: "the table"})
    robot.set_configuration(q)
    for obstacle in obstacles:
        for link in robot.moving_links():
            m = hand_margin if hand_margin is not None and link in robot.gripper_link_ids else margin
            if robot.has_collision_shape(link) and p.getClosestPoints(body, obstacle, m, linkIndexA=link,
                                                                      physicsClientId=client):
                return robot.link_name[link], f"within {m * 100:.1f} cm of {names.get(obstacle, obstacle)}"
    for a, b in self_collision_pairs(robot, self_margin):
        if p.getClosestPoints(body, body, self_margin, linkIndexA=a, linkIndexB=b, physicsClientId=client):
            return robot.link_name[a], f"touches {robot.link_name[b]}"
    held = robot.held
    if held is not None:
        for obstacle in obstacles:
            if p.getClosestPoints(held.body, obstacle, held_margin, physicsClientId=client):
                return "held", f"within {held_margin * 100:.1f} cm of {names.get(obstacle, obstacle)}"
    return None


# -- OMPL ---------------------------------------------------------------------------------------
def _quiet_ompl() -> None:
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_ERROR)


def plan_joint_motion(start: Configuration, goal: Configuration, *, lower: np.ndarray, upper: np.ndarray,
                      collision_fn: CollisionFn, planner: str = DEFAULT_PLANNER, timeout: float = 2.0,
                      resolution: float = 0.02, simplify: bool = True, attempts: int = 3) -> PlanResult:
    """A collision-free joint path from `start` to `goal` (OMPL), or why there is none.

    A straight segment is tried first (no planner needed when it is free). `resolution` is the
    largest joint step between two checked states (radians).
    """
    started = time.perf_counter()
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    extend_fn = get_extend_fn(resolution)

    def result(status: MotionStatus, path=None, message: str = "") -> PlanResult:
        return PlanResult(status, path, time.perf_counter() - started, planner, message)

    if collision_fn(start):
        return result(MotionStatus.IN_COLLISION, message="the start configuration is in collision")
    if collision_fn(goal):
        return result(MotionStatus.IN_COLLISION, message="the goal configuration is in collision")
    if segment_is_free(start, goal, extend_fn, collision_fn):
        return result(MotionStatus.OK, np.stack([start, goal]), "straight segment")
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; known planners are: {', '.join(PLANNERS)}")
    for _ in range(attempts):
        path = _ompl_solve(start, goal, lower, upper, collision_fn, planner, timeout, resolution, simplify)
        if path is None:
            return result(MotionStatus.NO_PATH, message=f"{planner} found no path in {timeout:.1f} s")
        # OMPL checks motions at its own sample points; a path that clips an obstacle between
        # them (possible only within `resolution`, inside the margin) is planned again
        if path_is_free(path, extend_fn, collision_fn):
            return result(MotionStatus.OK, path, planner)
    return result(MotionStatus.NO_PATH, message=f"{planner}'s paths collide between OMPL's checked states")


def _ompl_solve(start, goal, lower, upper, collision_fn, planner, timeout, resolution, simplify) -> np.ndarray | None:
    from ompl import base as ob
    from ompl import geometric as og

    _quiet_ompl()
    dof = len(start)
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for i in range(dof):
        bounds.setLow(i, float(min(lower[i], start[i], goal[i])))
        bounds.setHigh(i, float(max(upper[i], start[i], goal[i])))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)

    def valid(state) -> bool:
        return bool(not collision_fn(np.array([state[i] for i in range(dof)])))

    setup.setStateValidityChecker(valid)
    information = setup.getSpaceInformation()
    information.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
    setup.setPlanner(getattr(og, planner)(information))
    start_state, goal_state = space.allocState(), space.allocState()
    for i in range(dof):
        start_state[i], goal_state[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(start_state, goal_state)
    setup.solve(timeout)
    if not setup.haveExactSolutionPath():
        setup.clear()
        return None
    if simplify:
        setup.simplifySolution(min(0.5, timeout))
    solution = setup.getSolutionPath()
    path = np.array([[solution.getState(k)[i] for i in range(dof)] for k in range(solution.getStateCount())])
    setup.clear()
    return path


def plan_motion(robot: Robot, goal: Configuration, *, start: Configuration | None = None,
                obstacles: Sequence[int] | None = None, planner: str = DEFAULT_PLANNER, timeout: float = 2.0,
                margin: float = 0.01, resolution: float = 0.02) -> PlanResult:
    """Plan for `robot` from its current (or a given) configuration to `goal`; the world is left as it was."""
    start = robot.configuration() if start is None else start
    obstacles = world_obstacles(robot) if obstacles is None else obstacles
    kin = robot.kinematics
    with robot.saved_state():
        collision_fn = get_collision_fn(robot, obstacles, margin=margin)
        return plan_joint_motion(start, goal, lower=kin.lower, upper=kin.upper, collision_fn=collision_fn,
                                 planner=planner, timeout=timeout, resolution=resolution)
