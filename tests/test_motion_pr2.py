"""The PR2 (the paper's robot) can place: its shoulder housing never meets the table edge, its
fixed torso holds still under gravity, and it reaches, plans and executes over the workspace."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.execution import execute, time_parameterize
from assistant.motion.ik import solve_top_down, top_down_yaws
from assistant.motion.planning import get_collision_fn, plan_joint_motion, world_obstacles
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.scene.bullet import p
from assistant.scene.world import TABLE_HEIGHT, World


@pytest.fixture(scope="module")
def pr2_world():
    with World() as world:
        yield world, Robot(world, get_profile("pr2"))


def test_the_shoulder_housing_clears_the_table_at_every_pan_angle(pr2_world):
    """The housing hangs below the table top: touching the edge at some pan angle would cut the
    planner's space in two (the old camera-side base did at pan 1.0-1.1, between home and the table)."""
    world, robot = pr2_world
    kin = robot.kinematics
    housing = robot.link_index["l_shoulder_pan_link"]
    with robot.saved_state():
        for pan in np.linspace(kin.lower[0], kin.upper[0], 40):
            q = kin.home.copy()
            q[0] = pan
            robot.set_configuration(q)
            assert not p.getClosestPoints(robot.body, world.table, 0.015, linkIndexA=housing,
                                          physicsClientId=robot.client), pan


def test_the_torso_holds_still_under_gravity(pr2_world):
    """The torso lift carries ~120 kg: the hold-still motor uses the URDF's effort, so it does not sink."""
    world, robot = pr2_world
    torso = robot.joint_index["torso_lift_joint"]
    world.step(240)
    position = p.getJointState(robot.body, torso, physicsClientId=robot.client)[0]
    assert abs(position - robot.profile.fixed_joints["torso_lift_joint"]) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("xy", [(0.45, 0.25), (0.55, -0.25), (0.70, 0.0)])
def test_plans_and_executes_from_home_over_the_workspace(pr2_world, xy):
    """Top-down poses over the workspace, near corner to far edge, are reached from home."""
    world, robot = pr2_world
    kin = robot.kinematics
    robot.set_configuration(kin.home)
    robot.command(kin.home)
    collision = get_collision_fn(robot, world_obstacles(robot))
    with robot.saved_state():
        solutions = solve_top_down(kin, np.array([*xy, TABLE_HEIGHT + 0.15]), top_down_yaws(count=4), prefer=kin.home)
        goals = [s.q for s in solutions if not collision(s.q)]
        assert goals
        plan = plan_joint_motion(kin.home, goals[0], lower=kin.lower, upper=kin.upper, collision_fn=collision)
    assert plan.ok, plan.message
    assert execute(robot, time_parameterize(plan.path, robot.profile.max_joint_speed)).ok
    np.testing.assert_allclose(robot.world_T_tcp()[:2, 3], xy, atol=5e-3)
