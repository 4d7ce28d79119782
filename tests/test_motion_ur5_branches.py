"""The UR5's nearest IK branch can be one the planner cannot reach: `place` then tries another.

Placement task 2 (the ball right of the bunny) failed with "no path" on every candidate before:
local IK from home settles with the shoulder pan half a turn round, and RRTConnect finds no way
there past the table in its budget; the elbow-flipped branch is a straight segment away.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from assistant.motion.place import PlaceSettings, other_branches, place, place_poses
from assistant.motion.planning import MotionStatus, world_obstacles

TARGET = (0.448, 0.037, 0.625)
"""The first candidate of task 2 on the table, right of the bunny."""


@pytest.mark.slow
def test_other_branches_differ_in_the_arm_joints_and_are_free(ur5_holding):
    _, robot, _ = ur5_holding(2)
    settings = PlaceSettings()
    obstacles = world_obstacles(robot)
    with robot.saved_state():
        first, status, _ = place_poses(robot, np.array(TARGET), None, settings, obstacles)
        assert status is MotionStatus.OK
        others = other_branches(robot, first, None, settings, obstacles)
    assert others, "no other IK branch found"
    for other in others:
        assert np.max(np.abs(other.place[:3] - first.place[:3])) >= 0.5  # a full turn round counts (same_branch)
        assert np.allclose(other.tcp, first.tcp)


@pytest.mark.slow
def test_place_succeeds_through_another_branch_where_the_first_has_no_path(ur5_holding):
    world, robot, subject = ur5_holding(2)
    only_first = replace(PlaceSettings(), ik_branches=1)
    with robot.saved_state():
        stuck = place(world, robot, subject, TARGET, settings=only_first)
    assert stuck.status is MotionStatus.NO_PATH
    robot.set_configuration(robot.kinematics.home)
    outcome = place(world, robot, subject, TARGET)
    assert outcome.success, outcome.to_json()
    assert "IK branches tried" in outcome.stage("plan_approach").message
    assert outcome.error < 0.02
