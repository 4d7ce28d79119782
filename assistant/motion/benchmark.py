"""Motion benchmark: IK, planning and place timings and success over seeded random places.

Used by `assistant bench plan`. Each trial builds a world with a few obstacles at random free workspace spots, puts the subject
(a cube by default) into the gripper and places it on a random free table spot of the
workspace. A trial succeeds when every stage is ok and the resting object is within 2 cm of its
target. IK time per solve is measured separately on FK-generated reachable top-down poses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from assistant.motion.ik import solve_ik, top_down_pose
from assistant.motion.place import place
from assistant.motion.profiles import DEFAULT_ROBOT, get_profile
from assistant.motion.robot import Kinematics, Robot
from assistant.scene.assets import body_extents
from assistant.scene.catalog import get_object_type
from assistant.scene.world import TABLE_HEIGHT, WORKSPACE, World
from assistant.stages import Stage

OBSTACLES = ("box", "bowl", "can", "basket", "mug", "bottle", "brick", "plate")


@dataclass(frozen=True)
class BenchResult:
    robot: str
    trials: int
    successes: int
    ik_solve_ms_median: float
    ik_stage_ms_median: float
    plan_ms_median: float
    place_s_median: float
    statuses: dict[str, int]

    def to_json(self) -> dict:
        return dict(self.__dict__)


def _free_spot(rng: np.random.Generator, taken: list[tuple[float, float, float]], radius: float,
               slack: float = 0.0) -> tuple[float, float] | None:
    (x0, x1), (y0, y1) = WORKSPACE
    for _ in range(200):
        x, y = rng.uniform(x0 - slack, x1 + slack), rng.uniform(y0 - slack, y1 + slack)
        if all(math.hypot(x - a, y - b) > radius + r + 0.02 for a, b, r in taken):
            return float(x), float(y)
    return None


def ik_solve_times(robot_name: str, count: int = 50, seed: int = 0) -> list[float]:
    """Seconds per IK solve to reachable top-down poses (FK of a top-down solution at random spots)."""
    kin = Kinematics(get_profile(robot_name))
    rng = np.random.default_rng(seed)
    times = []
    (x0, x1), (y0, y1) = WORKSPACE
    while len(times) < count:
        pose = top_down_pose(np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), TABLE_HEIGHT + rng.uniform(0.03, 0.3)]),
                             float(rng.uniform(-math.pi, math.pi)))
        found = solve_ik(kin, pose)
        if found.success:
            result = solve_ik(kin, kin.world_T_tcp(found.q))
            times.append(result.seconds)
    return times


def bench_plan(robot_name: str = DEFAULT_ROBOT, trials: int = 20, seed: int = 0, subject: str = "cube",
               obstacles: int = 3) -> BenchResult:
    rng = np.random.default_rng(seed)
    profile = get_profile(robot_name)
    successes, ik_ms, plan_ms, place_s, statuses = 0, [], [], [], {}
    for _ in range(trials):
        with World() as world:
            robot = Robot(world, profile)
            taken: list[tuple[float, float, float]] = []
            for name in rng.choice(OBSTACLES, size=obstacles, replace=False):
                size = body_extents(get_object_type(str(name)))
                radius = float(np.hypot(size[0], size[1]) / 2)
                spot = _free_spot(rng, taken, radius)
                if spot is not None:
                    world.add_object(str(name), spot, float(rng.uniform(-math.pi, math.pi)))
                    taken.append((*spot, radius))
            world.settle()
            world.add_object(subject, (0.5, 0.6))
            robot.hold(subject)
            extents = world.objects[subject].extents
            spot = _free_spot(rng, taken, float(np.hypot(extents[0], extents[1]) / 2), slack=0.0)
            started = time.perf_counter()
            outcome = place(world, robot, subject, (spot[0], spot[1], TABLE_HEIGHT), yaw_hint=float(rng.uniform(-math.pi, math.pi)))
            place_s.append(time.perf_counter() - started)
            ok = outcome.success and outcome.error < 0.02
            successes += ok
            key = outcome.status.value if not outcome.success else ("ok" if ok else "missed_target")
            statuses[key] = statuses.get(key, 0) + 1
            ik_ms.append(outcome.stage(Stage.IK).seconds * 1e3)
            if outcome.stage(Stage.PLAN_APPROACH) is not None:
                plan_ms.append(outcome.stage(Stage.PLAN_APPROACH).seconds * 1e3)
    solve = ik_solve_times(robot_name, 50, seed)
    return BenchResult(robot_name, trials, successes, float(np.median(solve) * 1e3), float(np.median(ik_ms)),
                       float(np.median(plan_ms)) if plan_ms else math.nan, float(np.median(place_s)), statuses)
