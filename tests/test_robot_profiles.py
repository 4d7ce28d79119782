"""Robot profiles: every file in robots/ loads, and Pinocchio and PyBullet agree on its kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistant.motion.profiles import PROFILES, ProfileError, UnknownRobotError, get_profile, load_profile
from assistant.motion.robot import Robot
from assistant.scene.world import World


@pytest.mark.parametrize("name", ["panda", "ur5", "pr2"])
def test_the_three_robots_have_profiles(name):
    """The three robots (Panda, UR5, the paper's PR2) are known by name and their fields are consistent."""
    profile = get_profile(name)
    assert profile.name == name
    assert len(profile.home) == profile.dof
    assert all(len(seed) == profile.dof for seed in profile.ik_seeds)
    assert len(profile.gripper_open) == len(profile.gripper_joints) == len(profile.gripper_closed)


def test_unknown_robot_names_the_known_ones():
    """An unknown robot is a usage error that lists the profiles in robots/."""
    with pytest.raises(UnknownRobotError) as error:
        get_profile("wall-e")
    for name in PROFILES:
        assert name in str(error.value)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_pinocchio_and_pybullet_agree_on_the_tcp(name):
    """FK of the TCP in both engines agrees to well under 1 mm at random configurations."""
    with World() as world:
        robot = Robot(world, get_profile(name))
        rng = np.random.default_rng(0)
        for _ in range(10):
            q = rng.uniform(robot.kinematics.lower, robot.kinematics.upper)
            robot.set_configuration(q)
            np.testing.assert_allclose(robot.configuration(), q, atol=1e-9)
            pin_pose, bullet_pose = robot.world_T_tcp(q), robot.bullet_world_T_tcp()
            assert np.linalg.norm(pin_pose[:3, 3] - bullet_pose[:3, 3]) < 1e-3
            assert np.abs(pin_pose[:3, :3] - bullet_pose[:3, :3]).max() < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_home_is_inside_the_limits(name):
    """Home and every IK seed respect the margin-reduced joint limits."""
    with World() as world:
        kinematics = Robot(world, get_profile(name)).kinematics
        assert kinematics.within_limits(kinematics.home)
        for seed in kinematics.seeds:
            assert kinematics.within_limits(seed)


PANDA_TOML = (Path(__file__).parents[1] / "robots" / "panda.toml").read_text()


@pytest.mark.parametrize("old, new, words", [
    ("max_joint_speed = 1.0", "max_joint_speed = nan", "motion.max_joint_speed must be a finite number"),
    ("max_joint_speed = 1.0", "max_joint_speed = -1.0", "motion.max_joint_speed is -1.0"),
    ("joint_limit_margin = 0.03", "joint_limit_margin = \"wide\"", "arm.joint_limit_margin must be a finite number"),
    ("max_width = 0.08", "max_width = inf", "gripper.max_width must be a finite number"),
    ("home = [0.0, -1.5,", "home = [inf, -1.5,", "arm.home must be a list of finite numbers"),
    ("[motion]\n", "[motion_unused]\n", "missing field 'motion'"),
    ('name = "panda"', 'name = "panda"\nmotion = 3', "wrong type"),
    ("joint_limit_margin = 0.03", "joint_limit_margin = 0.03\nlimits = { elbow = [-3.0, 3.0] }",
     "arm.limits names 'elbow', which is not one of arm.joints"),
    ("joint_limit_margin = 0.03", "joint_limit_margin = 0.03\nlimits = { panda_joint1 = [3.0, -3.0] }",
     r"arm.limits.panda_joint1 is \[3, -3\]; give lower < upper"),
])
def test_a_robot_file_with_a_bad_number_names_the_field(old, new, words, tmp_path):
    """NaN, infinities (TOML allows both), negatives, strings and wrong types are ProfileErrors naming the field."""
    assert old in PANDA_TOML
    path = tmp_path / "panda.toml"
    text = PANDA_TOML.replace(old, new, 1)
    if "motion = 3" in new:  # a number where the [motion] table belongs
        text = text.replace("[motion]\n", "[motion_unused]\n")
    path.write_text(text)
    with pytest.raises(ProfileError, match=words):
        load_profile(path)
