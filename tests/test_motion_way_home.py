"""A place the arm could not leave again is refused before anything moves.

Placement task 58 (the UR5 puts the ball behind a reference): the drawn spots lie 21-27 cm from
the UR5's base; from above them, with the ball standing there, no planner finds a way home. Before
`check_home` the arm placed the ball and then stood stuck over it (a failed trial); now the place
stops while the ball is still held, and the caller can try another spot.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from assistant.motion.place import PlaceSettings, place, place_poses, way_home_after
from assistant.motion.planning import MotionStatus, world_obstacles
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.pipeline.evaluate import placement_task
from assistant.pipeline.run import RunRequest, run_instruction
from assistant.scene.world import TABLE_HEIGHT, World

BLOCKED = (0.76, -0.05, 0.625)
"""Behind task 58's reference, next to the UR5's base: the place poses are free, and RRTConnect finds no way home
from there past the placed object (in 0.5 s, and in 5 s)."""
OPEN = (0.45, 0.05, 0.625)
"""A spot in front of the UR5, well away from its base."""


def test_released_at_leaves_the_object_and_puts_everything_back():
    """Inside the probe the object stays where the place pose put it and is an obstacle; after
    it, the robot holds the object again, at home, with the object under the TCP."""
    world = World()
    robot = Robot(world, get_profile("panda"))
    with world:
        world.add_object("cube", (0.5, 0.45))
        robot.hold("cube")
        home_object, _ = world.pose("cube")
        settings = PlaceSettings()
        with robot.saved_state():
            poses, status, _ = place_poses(robot, np.array([0.5, -0.1, TABLE_HEIGHT]), None, settings,
                                           world_obstacles(robot))
        assert status is MotionStatus.OK
        with robot.released_at(poses.place) as body:
            assert robot.held is None
            assert body in world_obstacles(robot)
            robot.set_configuration(robot.kinematics.home)
            position, _ = world.pose("cube")
            assert np.hypot(position[0] - 0.5, position[1] + 0.1) < 0.01  # left behind, not carried home
        assert robot.held is not None and robot.held.name == "cube"
        assert np.allclose(robot.configuration(), robot.kinematics.home)
        assert np.allclose(world.pose("cube")[0], home_object, atol=1e-6)


@pytest.mark.slow
def test_a_place_with_no_way_home_stops_before_the_arm_moves(ur5_holding):
    world, robot, subject = ur5_holding(58)
    settings = replace(PlaceSettings(), plan_timeout=0.5)
    start = robot.configuration()
    outcome = place(world, robot, subject, BLOCKED, settings=settings)
    assert outcome.status is MotionStatus.NO_PATH
    assert [s.stage for s in outcome.stages] == ["ik", "plan_approach", "check_home"]
    assert f"no way home past the placed {subject}" in outcome.stage("check_home").message
    assert outcome.refused_for_the_way_home
    assert robot.held is not None and robot.held.name == subject
    assert np.allclose(robot.configuration(), start)
    position, _ = world.pose(subject)
    assert np.hypot(*(position[:2] - robot.world_T_tcp()[:2, 3])) < 1e-3  # still in the hand


def test_the_way_home_from_an_open_spot_is_found(ur5_holding):
    _, robot, _ = ur5_holding(58)
    settings = PlaceSettings()
    with robot.saved_state():
        poses, status, _ = place_poses(robot, np.array(OPEN), None, settings, world_obstacles(robot))
    assert status is MotionStatus.OK
    assert way_home_after(robot, poses, np.array(OPEN), settings).ok
    assert robot.held is not None


@pytest.mark.slow
def test_the_pipeline_moves_on_to_a_spot_it_can_leave():
    """Task 58 end to end with the shipped maps, the draw of seed 3: the first drawn spot is refused for the way
    home without costing an attempt, and a later one, away from the base, is placed and left."""
    instruction, spec = placement_task(58)
    trial = run_instruction(RunRequest(instruction, spec, "task 58", robot="ur5", heatmaps="model", seed=3))
    refused = [s for s in trial.stages if s.stage == "check_home" and s.status != "ok"]
    assert refused and all("no way home" in s.message for s in refused)
    assert trial.attempts == len(refused) + 1
    assert [s.stage for s in trial.stages].count("reach") == trial.attempts  # each exact check timed
    assert trial.status == "ok", [s for s in trial.stages if s.status != "ok"]
    assert [s.status for s in trial.stages if s.stage == "home"] == ["ok"]
