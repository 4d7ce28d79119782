"""Time-parameterised joint paths and their execution by position control in the World's simulation.

`time_parameterize` puts a trapezoidal speed profile on a piecewise-linear joint path: the path
parameter s is the largest joint displacement travelled so far, so no joint exceeds
`max_speed` (rad/s) and the path parameter's acceleration stays within `max_acceleration`.
`execute` streams the sampled positions and velocities to the arm's position controllers,
stepping the World, and reports `execution_failed` when the arm falls too far behind (blocked)
or does not arrive.

A `halt` check (a `HaltCheck`: `threading.Event.is_set`, or any callable) is polled with the
tracking check, every `check_every` physics steps (60 times a simulated second), so a halt asked
for between two waypoints is seen before the next one: the arm is then commanded to the
configuration it is at, with zero velocity, brakes against its force limits and holds there;
the result is `halted` with that configuration (`halted_at`) and the last waypoint it passed.
Without a check nothing is polled.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from assistant.motion.planning import MotionStatus
from assistant.motion.robot import Robot

HaltCheck = Callable[[], bool]
"""Polled while the arm moves; True asks it to stop where it is (e.g. `threading.Event().is_set`)."""
STILL_SPEED = 0.01
"""Joint speed below which a halted arm counts as holding, rad/s."""


@dataclass(frozen=True)
class Trajectory:
    """A joint path with a trapezoidal timing along its arc length."""

    waypoints: np.ndarray
    """(N, dof)."""
    arc: np.ndarray
    """(N,) path parameter at each waypoint (cumulative max-joint displacement)."""
    max_speed: float
    max_acceleration: float

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    @property
    def _ramp(self) -> tuple[float, float]:
        """(peak speed, ramp time) of the profile."""
        a, v = self.max_acceleration, self.max_speed
        if self.length < v * v / a:
            v = math.sqrt(self.length * a)
        return v, v / a

    @property
    def duration(self) -> float:
        if self.length <= 0:
            return 0.0
        v, ramp = self._ramp
        return 2 * ramp + (self.length - v * ramp) / v

    def progress(self, t: float) -> tuple[float, float]:
        """Path parameter s and its rate at time t."""
        v, ramp = self._ramp
        a, total, duration = self.max_acceleration, self.length, self.duration
        if total <= 0 or t >= duration:
            return total, 0.0
        if t <= 0:
            return 0.0, 0.0
        if t < ramp:
            return 0.5 * a * t * t, a * t
        if t > duration - ramp:
            left = duration - t
            return total - 0.5 * a * left * left, a * left
        return 0.5 * a * ramp * ramp + v * (t - ramp), v

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities at time t (clamped to the ends)."""
        s, rate = self.progress(t)
        k = int(np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.arc) - 2))
        span = self.arc[k + 1] - self.arc[k]
        if span <= 0:
            return self.waypoints[k + 1].copy(), np.zeros(self.waypoints.shape[1])
        fraction = (s - self.arc[k]) / span
        direction = (self.waypoints[k + 1] - self.waypoints[k]) / span
        return self.waypoints[k] + fraction * (self.waypoints[k + 1] - self.waypoints[k]), direction * rate


def time_parameterize(path: np.ndarray, max_speed: float, max_acceleration: float | None = None) -> Trajectory:
    """Trapezoidal timing of a joint path (default acceleration: reach full speed in 0.4 s)."""
    path = np.asarray(path, float)
    steps = np.max(np.abs(np.diff(path, axis=0)), axis=1) if len(path) > 1 else np.zeros(0)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if len(path) == 1:
        path, arc = np.stack([path[0], path[0]]), np.array([0.0, 0.0])
    return Trajectory(path, arc, max_speed, max_acceleration or max_speed / 0.4)


@dataclass(frozen=True)
class ExecutionResult:
    status: MotionStatus
    sim_seconds: float
    """Simulated time the motion took (including settling at the end)."""
    wall_seconds: float
    max_tracking_error: float
    """Largest joint error seen while following the trajectory, radians."""
    final_error: float
    """Joint error at the end, radians."""
    message: str = ""
    halted_at: tuple[float, ...] | None = None
    """Joint positions the arm holds after a halt; None when it was not halted."""
    waypoint: int = 0
    """Index of the last trajectory waypoint the arm had passed when it was halted."""
    stopping_seconds: float = 0.0
    """Simulated time from the halt being seen to the arm holding still."""

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.OK

    @property
    def halted(self) -> bool:
        return self.status is MotionStatus.HALTED


def execute(robot: Robot, trajectory: Trajectory, *, tolerance: float = 0.02, blocked_error: float = 0.25,
            settle_seconds: float = 1.0, check_every: int = 4, halt: HaltCheck | None = None,
            stop_seconds: float = 1.0) -> ExecutionResult:
    """Follow `trajectory` with position control, stepping the robot's World; `halt`: see the module docstring
    (polled before the first step too: a halt asked for before the motion leaves the arm where it is)."""
    started = time.perf_counter()
    world = robot.world
    dt = world.timestep
    steps = int(math.ceil(trajectory.duration / dt))
    worst = 0.0
    for k in range(steps + 1):
        if halt is not None and k % check_every == 0 and halt():
            return _hold(robot, trajectory, k * dt, started, worst, stop_seconds, check_every)
        q, qd = trajectory.sample(k * dt)
        robot.command(q, qd)
        world.step()
        if k % check_every == 0:
            error = float(np.max(np.abs(robot.configuration() - q)))
            worst = max(worst, error)
            if error > blocked_error:
                return ExecutionResult(MotionStatus.EXECUTION_FAILED, k * dt, time.perf_counter() - started, worst, error,
                                       f"the arm fell {error:.2f} rad behind the trajectory (blocked?)")
    goal = trajectory.waypoints[-1]
    robot.command(goal, np.zeros(len(goal)))
    settle_steps = int(math.ceil(settle_seconds / dt))
    error = float(np.max(np.abs(robot.configuration() - goal)))
    k = 0
    while error > tolerance and k < settle_steps:
        world.step(check_every)
        k += check_every
        error = float(np.max(np.abs(robot.configuration() - goal)))
    sim_seconds = (steps + 1 + k) * dt
    if error > tolerance:
        return ExecutionResult(MotionStatus.EXECUTION_FAILED, sim_seconds, time.perf_counter() - started, worst, error,
                               f"the arm stopped {error:.3f} rad from the goal")
    return ExecutionResult(MotionStatus.OK, sim_seconds, time.perf_counter() - started, worst, error)


def _hold(robot: Robot, trajectory: Trajectory, t: float, started: float, worst: float, stop_seconds: float,
          check_every: int) -> ExecutionResult:
    """Brake: command the arm to where it is, zero velocity, and step until it holds still (or `stop_seconds`)."""
    world, dt = robot.world, robot.world.timestep
    here = robot.configuration()
    robot.command(here, np.zeros(len(here)))
    s, _ = trajectory.progress(t)
    waypoint = int(np.clip(np.searchsorted(trajectory.arc, s + 1e-9, side="right") - 1, 0,
                           len(trajectory.arc) - 1))
    previous, k = here, 0
    while k < int(math.ceil(stop_seconds / dt)):
        world.step(check_every)
        k += check_every
        now = robot.configuration()
        speed = float(np.max(np.abs(now - previous))) / (check_every * dt)
        previous = now
        if speed < STILL_SPEED:
            break
    held = robot.configuration()
    hand = robot.world_T_tcp()[:3, 3]
    where = f"the hand at ({hand[0]:.3f}, {hand[1]:.3f}, {hand[2]:.3f}) m"
    return ExecutionResult(MotionStatus.HALTED, t + k * dt, time.perf_counter() - started, worst,
                           float(np.max(np.abs(held - trajectory.waypoints[-1]))),
                           f"halted after waypoint {waypoint} of {len(trajectory.waypoints) - 1}, {where}, "
                           f"still {k * dt:.3f} s after the halt was seen",
                           tuple(float(v) for v in held), waypoint, k * dt)
