"""The UR5's shoulder pan turns +-2 pi, as the real arm's does (`arm.limits`), not the URDF's +-pi.

A spot just in front of the base whose free IK branch has the pan near +pi (the arm reaching back
over itself) is unreachable with +-pi when something stands low beside the base: the upper arm's
shoulder end sweeps round at table height, and the only way to +pi is through the object. With
the real range the same pose is reached the other way round (pan near -pi - 0.2), and the IK
branch search counts that twin as another branch (`same_branch` does not wrap).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from assistant.motion.ik import same_branch
from assistant.motion.place import PlaceSettings, other_branches, place, place_poses
from assistant.motion.planning import MotionStatus, world_obstacles
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Kinematics
from assistant.pipeline.run import robot_holding
from assistant.scene.scene_file import parse_scene

SCENE = {"objects": [{"name": "box", "position": [0.561, -0.014], "yaw": -2.49},
                     {"name": "tray", "position": [0.72, 0.27], "yaw": -3.04}], "viewpoint": "oblique"}
"""A box in front of the UR5's base (at x 0.95) and a tray low beside it, across the pan's sweep."""


def _ring_on_the_box(profile):
    world = parse_scene(SCENE).build()
    robot = robot_holding(world, profile, "ring")
    return world, robot, (0.561, -0.023, world.geometry("box").z_max)


def test_the_ur5_pan_has_the_real_arms_range_in_ik_and_in_simulation():
    kinematics = Kinematics(get_profile("ur5"))
    margin = get_profile("ur5").joint_limit_margin
    assert kinematics.upper[0] == pytest.approx(2 * math.pi - margin)
    assert kinematics.lower[0] == pytest.approx(-2 * math.pi + margin)
    assert kinematics.upper[1] == pytest.approx(math.pi - margin)  # the other joints keep the URDF's


def test_a_joint_a_full_turn_round_is_another_branch():
    q = np.array([2.9, -1.6, 2.3, -2.3, -1.57, 0.0])
    assert same_branch(q, q + 0.3)
    assert not same_branch(q, q - np.array([2 * math.pi, 0, 0, 0, 0, 0]))


def test_the_branch_search_finds_the_pose_the_other_way_round():
    world, robot, target = _ring_on_the_box(get_profile("ur5"))
    try:
        settings, obstacles = PlaceSettings(), world_obstacles(robot)
        with robot.saved_state():
            first, status, _ = place_poses(robot, np.array(target), None, settings, obstacles)
            assert status is MotionStatus.OK and first.place[0] > 2.5  # local IK from home: half a turn round
            others = other_branches(robot, first, None, settings, obstacles)
        twins = [o for o in others if abs(o.place[0] - (first.place[0] - 2 * math.pi)) < 0.1]
        assert twins, [o.place[:3] for o in others]
        assert np.allclose(twins[0].place[1:3], first.place[1:3], atol=0.1)  # the same arm shape, pan a turn lower
    finally:
        world.close()


@pytest.mark.slow
def test_the_place_past_an_object_by_the_base_needs_the_real_pan_range():
    """With the URDF's +-pi the planner finds no path to any branch; with +-2 pi a straight segment."""
    narrow = replace(get_profile("ur5"), joint_limits={})
    world, robot, target = _ring_on_the_box(narrow)
    try:
        stuck = place(world, robot, "ring", target)
    finally:
        world.close()
    assert stuck.status is MotionStatus.NO_PATH, stuck.to_json()
    world, robot, target = _ring_on_the_box(get_profile("ur5"))
    try:
        outcome = place(world, robot, "ring", target)
    finally:
        world.close()
    assert outcome.success, outcome.to_json()
    assert outcome.error < 0.02
