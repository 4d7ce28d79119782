"""Planning callables (no OMPL needed), the PyBullet collision checker, and OMPL around an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.execution import execute, time_parameterize
from assistant.motion.ik import solve_top_down, top_down_yaws
from assistant.motion.planning import (
    MotionStatus,
    get_collision_fn,
    get_distance_fn,
    get_extend_fn,
    get_sample_fn,
    path_is_free,
    plan_joint_motion,
    plan_motion,
    segment_is_free,
    world_obstacles,
)
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.scene.world import TABLE_HEIGHT, World


def test_sample_fn_stays_inside_the_limits():
    """Samples lie inside [lower, upper] and repeat with the same seed."""
    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 0.5])
    samples = [get_sample_fn(lower, upper, np.random.default_rng(1))() for _ in range(3)]
    assert all(np.all(s >= lower) and np.all(s <= upper) for s in samples)
    np.testing.assert_array_equal(get_sample_fn(lower, upper, np.random.default_rng(1))(), samples[0])


def test_extend_fn_steps_no_joint_further_than_the_resolution():
    """Interpolation ends exactly at the goal, and no step moves a joint more than the resolution."""
    steps = list(get_extend_fn(0.1)(np.zeros(2), np.array([0.35, -0.05])))
    assert len(steps) == 4
    np.testing.assert_allclose(steps[-1], [0.35, -0.05])
    previous = np.zeros(2)
    for q in steps:
        assert np.max(np.abs(q - previous)) <= 0.1 + 1e-12
        previous = q


def test_distance_fn_is_weighted_euclidean():
    assert get_distance_fn()(np.zeros(2), np.array([3.0, 4.0])) == pytest.approx(5.0)
    assert get_distance_fn(np.array([0.0, 1.0]))(np.zeros(2), np.array([3.0, 4.0])) == pytest.approx(4.0)


def test_segment_and_path_checks_with_a_toy_collision_fn():
    """A segment through a forbidden band is caught; a detour around it is free."""
    def collision(q):
        return bool(abs(q[0]) < 0.1 and q[1] < 0.5)

    extend = get_extend_fn(0.05)
    assert not segment_is_free(np.array([-1.0, 0.0]), np.array([1.0, 0.0]), extend, collision)
    detour = np.array([[-1.0, 0.0], [-1.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    assert path_is_free(detour, extend, collision)


def test_ompl_plans_around_a_toy_obstacle():
    """RRTConnect finds a path around a wall in a 2-D toy space, planning with a margin of one
    resolution step; the path clears the true wall at a five times finer resolution."""
    def collision(q, margin=0.0):
        return bool(abs(q[0]) < 0.1 + margin and q[1] < 0.5 + margin)

    result = plan_joint_motion(np.array([-0.8, 0.0]), np.array([0.8, 0.0]), lower=np.array([-1.0, -1.0]),
                               upper=np.array([1.0, 1.0]), collision_fn=lambda q: collision(q, 0.01),
                               timeout=2.0, resolution=0.01)
    assert result.status is MotionStatus.OK
    assert len(result.path) > 2
    assert path_is_free(result.path, get_extend_fn(0.002), collision)


def test_time_parameterisation_respects_the_speed_limit():
    """No joint moves faster than max_speed; the trajectory starts and ends at rest on the path ends."""
    path = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, 1.5]])
    trajectory = time_parameterize(path, max_speed=0.5, max_acceleration=1.0)
    times = np.linspace(0, trajectory.duration, 400)
    samples = np.array([trajectory.sample(t)[0] for t in times])
    speeds = np.abs(np.diff(samples, axis=0)) / np.diff(times)[:, None]
    assert speeds.max() <= 0.5 + 1e-6
    np.testing.assert_allclose(trajectory.sample(0.0)[0], path[0])
    np.testing.assert_allclose(trajectory.sample(trajectory.duration + 1)[0], path[-1])
    np.testing.assert_allclose(trajectory.sample(trajectory.duration)[1], 0.0, atol=1e-9)


@pytest.fixture()
def panda_world():
    with World() as world:
        yield world, Robot(world, get_profile("panda"))


def test_collision_fn_sees_the_table_and_leaves_the_robot_as_it_was(panda_world):
    """A configuration with the hand under the table top collides; home does not; probes restore the state."""
    world, robot = panda_world
    below = solve_top_down(robot.kinematics, np.array([0.5, 0.0, TABLE_HEIGHT - 0.05]), top_down_yaws(count=2))
    assert below
    before = robot.configuration()
    with robot.saved_state():
        collision = get_collision_fn(robot, world_obstacles(robot))
        assert collision(below[0].q)
        assert not collision(robot.kinematics.home)
    np.testing.assert_allclose(robot.configuration(), before)


@pytest.mark.slow
def test_collision_fn_sees_an_obstacle_and_the_planner_goes_around_it(panda_world):
    """A cube (floating, physics not stepped) on the straight joint path between home and a goal: the straight segment collides, and
    the planner returns a path that avoids the box (or says no_path, never a colliding path)."""
    world, robot = panda_world
    kin = robot.kinematics
    goal = solve_top_down(kin, np.array([0.45, 0.0, TABLE_HEIGHT + 0.08]), top_down_yaws(0.0, 0.0), prefer=kin.home)[0].q
    extend = get_extend_fn(0.02)
    for fraction in (0.5, 0.4, 0.6, 0.3, 0.7):  # a spot on the TCP's way where the ends stay free
        with robot.saved_state():
            robot.set_configuration(kin.home + fraction * (goal - kin.home))
            middle = robot.world_T_tcp()[:3, 3]
        world.add_object("cube", (float(middle[0]), float(middle[1])), bottom_z=float(middle[2]) - 0.025, drop=0.0)
        with robot.saved_state():
            collision = get_collision_fn(robot, world_obstacles(robot))
            if not collision(goal) and not collision(kin.home):
                break
        world.remove_object("cube")
    else:
        pytest.fail("no obstacle spot with free ends")
    with robot.saved_state():
        assert not segment_is_free(kin.home, goal, extend, collision)
    result = plan_motion(robot, goal, timeout=5.0)
    assert result.status in (MotionStatus.OK, MotionStatus.NO_PATH)
    if result.ok:
        assert len(result.path) > 2
        with robot.saved_state():
            assert path_is_free(result.path, get_extend_fn(0.01), get_collision_fn(robot, world_obstacles(robot)))
    np.testing.assert_allclose(robot.configuration(), kin.home, atol=1e-9)


def test_start_in_collision_is_reported(panda_world):
    world, robot = panda_world
    below = solve_top_down(robot.kinematics, np.array([0.5, 0.0, TABLE_HEIGHT - 0.05]), top_down_yaws(count=2))[0].q
    result = plan_motion(robot, robot.kinematics.home, start=below)
    assert result.status is MotionStatus.IN_COLLISION


def test_execution_follows_a_planned_path(panda_world):
    """Position control brings the simulated arm to the end of a time-parameterised path."""
    world, robot = panda_world
    kin = robot.kinematics
    goal = solve_top_down(kin, np.array([0.5, 0.1, TABLE_HEIGHT + 0.15]), top_down_yaws(count=2), prefer=kin.home)[0].q
    plan = plan_motion(robot, goal)
    assert plan.ok
    result = execute(robot, time_parameterize(plan.path, 1.5))
    assert result.ok
    assert np.max(np.abs(robot.configuration() - goal)) < 0.02
