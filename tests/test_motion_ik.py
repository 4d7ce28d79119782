"""Pinocchio IK: FK -> IK round trips, top-down poses, and failure for unreachable targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assistant.motion.ik import reachable_top_down, solve_ik, solve_top_down, top_down_pose, top_down_yaws
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Kinematics
from assistant.scene.world import TABLE_HEIGHT


@pytest.fixture(scope="module")
def panda() -> Kinematics:
    return Kinematics(get_profile("panda"))


@pytest.mark.slow
def test_round_trip_at_random_reachable_top_down_poses(panda):
    """Random top-down pose made reachable by construction (FK of an IK solution at a random table
    point and yaw) -> IK from the default seeds -> error below 1 mm / 0.01 rad, within limits."""
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 20:
        point = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.28, 0.28), TABLE_HEIGHT + rng.uniform(0.02, 0.3)])
        yaw = float(rng.uniform(-math.pi, math.pi))
        found = solve_ik(panda, top_down_pose(point, yaw), seeds=[rng.uniform(panda.lower, panda.upper)])
        if not found.success:
            continue
        target = panda.world_T_tcp(found.q)  # FK of a reachable configuration
        result = solve_ik(panda, target)
        assert result.success
        pose = panda.world_T_tcp(result.q)
        assert np.linalg.norm(pose[:3, 3] - target[:3, 3]) < 1e-3
        angle = math.acos(np.clip((np.trace(pose[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1))
        assert angle < 0.01
        assert panda.within_limits(result.q)
        checked += 1


def test_round_trip_from_random_configurations(panda):
    """FK of random configurations -> IK -> the same TCP pose (any configuration that reaches it)."""
    rng = np.random.default_rng(4)
    successes = 0
    for _ in range(20):
        target = panda.world_T_tcp(rng.uniform(panda.lower, panda.upper))
        result = solve_ik(panda, target)
        if result.success:
            successes += 1
            assert np.linalg.norm(panda.world_T_tcp(result.q)[:3, 3] - target[:3, 3]) < 1e-3
    assert successes >= 18


def test_top_down_solutions_point_down_at_the_requested_yaw(panda):
    """A top-down solution has the TCP z axis pointing down and the x axis at the solved yaw."""
    results = solve_top_down(panda, np.array([0.5, 0.1, TABLE_HEIGHT + 0.05]), top_down_yaws(0.4, 0.0))
    assert results
    pose = panda.world_T_tcp(results[0].q)
    np.testing.assert_allclose(pose[:3, 2], [0, 0, -1], atol=1e-3)
    difference = math.atan2(pose[1, 0], pose[0, 0]) - results[0].yaw
    assert abs(math.atan2(math.sin(difference), math.cos(difference))) < 1e-2


@pytest.mark.slow
def test_unreachable_target_reports_failure(panda):
    """A target 2 m away: IK says so (no configuration, the error it could not close)."""
    result = solve_ik(panda, top_down_pose(np.array([-1.0, 0.0, TABLE_HEIGHT + 0.1]), 0.0))
    assert not result.success
    assert result.q is None
    assert result.position_error > 0.5
    assert not solve_top_down(panda, np.array([-1.0, 0.0, TABLE_HEIGHT + 0.1]), top_down_yaws(count=2))
    assert not reachable_top_down(panda, np.array([-1.0, 0.0, TABLE_HEIGHT + 0.1])).success


def test_the_workspace_is_reachable_top_down(panda):
    """Every corner and the centre of the workspace can be placed on, top-down."""
    for x in (0.30, 0.50, 0.70):
        for y in (-0.28, 0.0, 0.28):
            assert reachable_top_down(panda, np.array([x, y, TABLE_HEIGHT + 0.05])).success, (x, y)


def test_yaw_candidates_keep_the_footprint():
    """With a requested object yaw, the TCP yaws differ from it by the grasp offset and half turns only."""
    yaws = top_down_yaws(0.3, math.pi / 2)
    assert len(yaws) == 2
    for yaw in yaws:
        turns = (yaw + math.pi / 2 - 0.3) / math.pi
        assert abs(turns - round(turns)) < 1e-9
    assert len(top_down_yaws(0.3, 0.0, square=True)) == 4
