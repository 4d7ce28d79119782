"""Inverse kinematics with Pinocchio: damped least squares to a TCP pose, top-down places.

`solve_ik` drives the TCP to one pose `world_T_tcp` from several seeds (the profile's seeds,
the SRDF reference posture first, then seeded random ones) and keeps every iterate inside the
margin-reduced joint limits. It reports failure (with the best error reached) instead of
returning a pose that misses the target.

`solve_top_down` tries several TCP yaws for a top-down pose (TCP z pointing down) and ranks the
solutions: yaws that give the held object the requested footprint first, then the smallest
joint-space distance from a preferred configuration (where the arm comes from).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from assistant.motion.robot import Kinematics


@dataclass(frozen=True)
class IKSettings:
    """Damped least-squares parameters and tolerances."""

    position_tolerance: float = 1e-4
    """Metres: a solution is within this of the target position."""
    orientation_tolerance: float = 1e-3
    """Radians: and within this of the target orientation."""
    max_iterations: int = 150
    damping: float = 1e-6
    step: float = 1.0
    """Fraction of the damped least-squares step taken per iteration."""
    max_step: float = 0.4
    """Largest joint change per iteration, radians."""
    random_seeds: int = 6
    """Random seeds tried after the profile's seeds."""
    seed: int = 0
    """RNG seed for the random seeds (repeatable)."""


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK query."""

    success: bool
    q: np.ndarray | None
    """Joint configuration (profile order) when successful, else None."""
    position_error: float
    """Metres, of the best iterate."""
    orientation_error: float
    """Radians, of the best iterate."""
    iterations: int
    """Total damped least-squares iterations over all seeds tried."""
    seconds: float
    yaw: float = float("nan")
    """TCP yaw of a top-down solution (radians, about world z)."""
    seeds_tried: int = 0


def top_down_pose(position: np.ndarray, yaw: float) -> np.ndarray:
    """world_T_tcp with the TCP at `position`, z axis pointing down, x axis at `yaw` about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # Rz(yaw) @ Rx(pi)
    pose[:3, 3] = position
    return pose


def _errors(kin: Kinematics, data: pin.Data, q: np.ndarray, base_T_goal: pin.SE3) -> tuple[np.ndarray, pin.SE3]:
    pin.framesForwardKinematics(kin.model, data, kin.pin_configuration(q))
    current_T_goal = data.oMf[kin.tool_frame_id].actInv(base_T_goal)
    return pin.log6(current_T_goal).vector, current_T_goal


def _solve_from(kin: Kinematics, data: pin.Data, base_T_goal: pin.SE3, seed: np.ndarray,
                settings: IKSettings) -> tuple[bool, np.ndarray, float, float, int]:
    q = np.clip(seed.astype(float), kin.lower, kin.upper)
    best = (math.inf, math.inf, q)
    for iteration in range(1, settings.max_iterations + 1):
        error, current_T_goal = _errors(kin, data, q, base_T_goal)
        position_error, orientation_error = float(np.linalg.norm(error[:3])), float(np.linalg.norm(error[3:]))
        if position_error + 0.1 * orientation_error < best[0] + 0.1 * best[1]:
            best = (position_error, orientation_error, q.copy())
        if position_error < settings.position_tolerance and orientation_error < settings.orientation_tolerance:
            return True, q, position_error, orientation_error, iteration
        jacobian = pin.computeFrameJacobian(kin.model, data, kin.pin_configuration(q), kin.tool_frame_id, pin.LOCAL)
        jacobian = -pin.Jlog6(current_T_goal.inverse()) @ kin.jacobian_columns(jacobian)
        dq = -jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + settings.damping * np.eye(6), error)
        largest = float(np.max(np.abs(dq)))
        if largest > settings.max_step:
            dq *= settings.max_step / largest
        q = np.clip(q + settings.step * dq, kin.lower, kin.upper)
    return False, best[2], best[0], best[1], settings.max_iterations


def solve_ik(kin: Kinematics, world_T_tcp: np.ndarray, *, seeds: list[np.ndarray] | None = None,
             settings: IKSettings = IKSettings(), data: pin.Data | None = None) -> IKResult:
    """Joint configuration that puts the TCP at `world_T_tcp`, within the margin-reduced limits.

    Seeds are tried in order (`seeds`, default: the profile's), then `settings.random_seeds`
    random ones; the first converged solution is returned.
    """
    started = time.perf_counter()
    data = data if data is not None else kin.model.createData()
    base_T_tcp = np.linalg.inv(kin.world_T_base) @ world_T_tcp @ np.linalg.inv(kin.tool_T_tcp)
    base_T_goal = pin.SE3(base_T_tcp[:3, :3], base_T_tcp[:3, 3])
    rng = np.random.default_rng(settings.seed)
    candidates = list(kin.seeds if seeds is None else seeds)
    candidates += [rng.uniform(kin.lower, kin.upper) for _ in range(settings.random_seeds)]
    iterations = 0
    best_position, best_orientation = math.inf, math.inf
    for tried, seed in enumerate(candidates, start=1):
        ok, q, position_error, orientation_error, used = _solve_from(kin, data, base_T_goal, seed, settings)
        iterations += used
        if ok:
            return IKResult(True, q, position_error, orientation_error, iterations, time.perf_counter() - started,
                            seeds_tried=tried)
        if position_error < best_position:
            best_position, best_orientation = position_error, orientation_error
    return IKResult(False, None, best_position, best_orientation, iterations, time.perf_counter() - started,
                    seeds_tried=len(candidates))


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def same_branch(a: np.ndarray, b: np.ndarray) -> bool:
    """Two IK solutions lie in the same branch when their first three joints agree within 0.5 rad.

    Not wrapped: a joint a full turn round (a UR5's pan at -3.4 and at 2.9, `arm.limits`) reaches the
    same pose by another way through joint space, so for the planner it is another branch."""
    return bool(np.all(np.abs((np.asarray(a, float) - np.asarray(b, float))[:3]) < 0.5))


def top_down_yaws(object_yaw: float | None = None, yaw_offset: float = 0.0, *, square: bool = False,
                  count: int = 8) -> list[float]:
    """TCP yaws to try, best first.

    With an `object_yaw` (the yaw the held object should have), the TCP yaw is
    `object_yaw - yaw_offset` and its half-turn (the same footprint); a `square` footprint adds
    the quarter turns. Without one, `count` yaws spread over a half-turn (a parallel gripper is
    symmetric) and their half-turns.
    """
    if object_yaw is not None:
        base = object_yaw - yaw_offset
        turns = (0.0, math.pi, math.pi / 2, -math.pi / 2) if square else (0.0, math.pi)
        return [wrap_angle(base + t) for t in turns]
    spread = [i * math.pi / count for i in range(count)]
    return [wrap_angle(y + t) for y in spread for t in (0.0, math.pi)]


def solve_top_down(kin: Kinematics, position: np.ndarray, yaws: list[float], *,
                   prefer: np.ndarray | None = None, settings: IKSettings = IKSettings(),
                   limit: int | None = None) -> list[IKResult]:
    """Top-down IK at each yaw; successful results, ranked by joint distance from `prefer`.

    `prefer` defaults to the profile's first seed. The list is empty when no yaw is reachable;
    `limit` stops after that many successes (in yaw order, before ranking).
    """
    data = kin.model.createData()
    prefer = kin.seeds[0] if prefer is None else prefer
    seeds = [prefer, *kin.seeds]
    found: list[IKResult] = []
    for yaw in yaws:
        result = solve_ik(kin, top_down_pose(np.asarray(position, float), yaw), seeds=seeds, settings=settings, data=data)
        if result.success:
            found.append(replace(result, yaw=yaw))
            if limit is not None and len(found) >= limit:
                break
    return sorted(found, key=lambda r: float(np.linalg.norm(r.q - prefer)))


def reachable_top_down(kin: Kinematics, position: np.ndarray, *, settings: IKSettings = IKSettings(random_seeds=2),
                       count: int = 4) -> IKResult:
    """A quick reachability probe (any yaw); the unsuccessful result carries the best error."""
    results = solve_top_down(kin, position, top_down_yaws(count=count), settings=settings, limit=1)
    if results:
        return results[0]
    return solve_ik(kin, top_down_pose(np.asarray(position, float), 0.0), settings=settings)
