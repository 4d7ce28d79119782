"""Home configurations keep every robot out of the camera's view of the workspace (real renders)."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.planning import get_collision_fn, world_obstacles
from assistant.motion.profiles import PROFILES, get_profile
from assistant.motion.robot import Robot
from assistant.motion.views import occluded_fraction, segments_cross_box
from assistant.scene.camera import named_viewpoints
from assistant.scene.world import TABLE_HEIGHT, World


def test_segments_cross_box():
    """The slab test: through, beside, ending before, starting inside."""
    lower, upper = np.zeros(3), np.ones(3)
    starts = np.array([[-1, 0.5, 0.5], [-1, 2, 0.5], [-1, 0.5, 0.5], [0.5, 0.5, 0.5]], float)
    ends = np.array([[2, 0.5, 0.5], [2, 2, 0.5], [-0.5, 0.5, 0.5], [3, 3, 3]], float)
    assert segments_cross_box(starts, ends, lower, upper).tolist() == [True, False, False, True]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_home_does_not_hide_the_workspace(name):
    """At home (holding a 20 cm bottle) no robot pixel stands between a named viewpoint and the
    workspace, and home is collision-free."""
    with World() as world:
        robot = Robot(world, get_profile(name))
        world.add_object("bottle", (0.5, 0.6))
        robot.hold("bottle")
        for viewpoint in named_viewpoints(TABLE_HEIGHT).values():
            observation = world.render(viewpoint)
            assert occluded_fraction(observation, robot.body) == 0.0, viewpoint.name
            held = observation.segmentation == world.objects["bottle"].body
            assert occluded_fraction(observation, world.objects["bottle"].body) == 0.0 or not held.any()
        with robot.saved_state():
            assert not get_collision_fn(robot, world_obstacles(robot))(robot.kinematics.home)


def test_a_camera_side_panda_would_hide_the_workspace():
    """Why the panda stands at the far edge: moved to x = 0 (camera side) it hides the workspace."""
    import dataclasses

    profile = dataclasses.replace(get_profile("panda"), base_xyz_on_table=(0.0, 0.0, 0.0), base_rpy=(0.0, 0.0, 0.0))
    with World() as world:
        robot = Robot(world, profile)
        observation = world.render(named_viewpoints(TABLE_HEIGHT)["oblique"])
        assert occluded_fraction(observation, robot.body) > 0.05
