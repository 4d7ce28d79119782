"""Holding and the staged place: the cube goes from the gripper onto a table spot and rests there."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.place import NotHeldError, PlaceOutcome, place
from assistant.motion.planning import MotionStatus
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.scene.world import TABLE_HEIGHT, World

STAGES = ["ik", "plan_approach", "check_home", "approach", "descend", "release", "retreat", "plan_home", "home", "settle"]


def _held_world(subject: str = "cube") -> tuple[World, Robot]:
    world = World()
    robot = Robot(world, get_profile("panda"))
    world.add_object(subject, (0.5, 0.45))  # off the workspace; hold() takes it into the gripper
    robot.hold(subject)
    return world, robot


def test_hold_puts_the_object_under_the_tcp():
    """A held cube sits centred under the top-down TCP and follows the arm when it is teleported."""
    world, robot = _held_world()
    with world:
        tcp = robot.world_T_tcp()[:3, 3]
        position, _ = world.pose("cube")
        assert np.hypot(*(position[:2] - tcp[:2])) < 1e-6
        robot.set_configuration(robot.kinematics.seeds[0])
        position, _ = world.pose("cube")
        assert np.linalg.norm(position - robot.world_T_tcp()[:3, 3]) < 0.03


def test_place_needs_the_object_in_the_gripper():
    """Placing an object the robot does not hold is a typed error naming both objects."""
    world, robot = _held_world()
    with world:
        world.add_object("ball", (0.5, 0.0))
        with pytest.raises(NotHeldError, match="cube.*ball|ball.*cube"):
            place(world, robot, "ball", (0.5, 0.1, TABLE_HEIGHT))


@pytest.mark.slow
def test_unreachable_target_is_out_of_reach():
    """A target 1.5 m from the robot stops at the IK stage, and nothing moved."""
    world, robot = _held_world()
    with world:
        outcome = place(world, robot, "cube", (-0.6, 0.0, TABLE_HEIGHT))
        assert outcome.status is MotionStatus.OUT_OF_REACH
        assert [s.stage for s in outcome.stages] == ["ik"]
        assert robot.held is not None


@pytest.mark.slow
def test_place_a_cube_on_the_table():
    """The full staged place ends with the cube resting within 2 cm of the target, upright, the
    arm back home, every stage ok and timed."""
    world, robot = _held_world()
    with world:
        target = (0.55, -0.12, TABLE_HEIGHT)
        outcome = place(world, robot, "cube", target, yaw_hint=0.3)
        assert isinstance(outcome, PlaceOutcome)
        assert outcome.success, outcome.to_json()
        assert [s.stage for s in outcome.stages] == STAGES
        assert all(s.seconds >= 0 for s in outcome.stages)
        assert outcome.error < 0.02
        assert abs(outcome.final_position[2] - TABLE_HEIGHT) < 0.005
        assert robot.held is None
        assert np.max(np.abs(robot.configuration() - robot.kinematics.home)) < 0.02


@pytest.mark.slow
def test_place_next_to_another_object():
    """A place beside a box (the box is an obstacle) succeeds and leaves the box where it was."""
    world, robot = _held_world("block")
    with world:
        world.add_object("box", (0.45, 0.05))
        world.settle()
        before, _ = world.pose("box")
        outcome = place(world, robot, "block", (0.45, -0.17, TABLE_HEIGHT), yaw_hint=0.0)
        assert outcome.success, outcome.to_json()
        assert outcome.error < 0.02
        after, _ = world.pose("box")
        assert np.linalg.norm(after - before) < 0.005


def test_no_higher_release_where_the_held_object_does_not_fit():
    """A cube whose footprint overlaps a bowl's wall at the target is not dropped from above the rim
    (it would land on the wall, tilted): no release height is offered there, while at the bowl's
    centre a higher release (the hand clears the rim) is."""
    from assistant.motion.place import PlaceSettings, place_poses, place_tcp_position
    from assistant.motion.planning import world_obstacles

    world, robot = _held_world()
    with world:
        world.add_object("bowl", (0.55, 0.0))
        floor = world.geometry("bowl").interior.z_min
        obstacles = world_obstacles(robot)
        settings = PlaceSettings(try_branches=False)
        with robot.saved_state():
            over_wall, status, message = place_poses(robot, np.array([0.55 + 0.065, 0.0, floor]), None, settings,
                                                     obstacles)
        assert over_wall is None and status is MotionStatus.IN_COLLISION
        assert "does not fit where it would land" in message
        with robot.saved_state():
            centre, status, _ = place_poses(robot, np.array([0.55, 0.0, floor]), None, settings, obstacles)
        assert centre is not None
        usual = place_tcp_position(robot, np.array([0.55, 0.0, floor]), settings.release_clearance,
                                   settings.min_tcp_height)
        assert centre.tcp[2] > usual[2]


def test_a_place_where_the_hand_meets_the_scene_at_the_target_is_not_searched_in_other_branches(monkeypatch):
    """The hand and the held object hang from the TCP the same way in every IK branch: where they meet a bowl's
    wall at the target (5 cm off its centre) at every yaw, each branch of each yaw collides there too, and
    `place_poses` goes to no other branch; at the centre the hand is clear at every yaw."""
    import assistant.motion.place as place_module
    from assistant.motion.ik import solve_top_down
    from assistant.motion.place import (PlaceSettings, blocked_at_target, branch_solutions, candidate_yaws,
                                        place_poses, place_tcp_position)
    from assistant.motion.planning import get_collision_fn, world_obstacles

    world, robot = _held_world()
    with world:
        world.add_object("bowl", (0.55, 0.0))
        floor = world.geometry("bowl").interior.z_min
        obstacles = world_obstacles(robot)
        settings = PlaceSettings(drop_heights=(0.0,))
        collision = get_collision_fn(robot, obstacles, margin=settings.margin, held_margin=settings.held_margin,
                                     hand_margin=settings.hand_margin)
        yaws = candidate_yaws(robot, None)

        def local_solutions(target):
            tcp = place_tcp_position(robot, np.array(target), settings.release_clearance, settings.min_tcp_height)
            return tcp, solve_top_down(robot.kinematics, tcp, yaws, prefer=robot.configuration(), settings=settings.ik)

        with robot.saved_state():
            _, centre = local_solutions([0.55, 0.0, floor])
            assert len(centre) == len(yaws) and not any(blocked_at_target(robot, s.q, obstacles, settings)
                                                        for s in centre)
            tcp, off = local_solutions([0.60, 0.0, floor])
            assert len(off) == len(yaws) and all(blocked_at_target(robot, s.q, obstacles, settings) for s in off)
            others = branch_solutions(robot, tcp, yaws, settings, [s.q for s in off], robot.configuration())
            assert others and all(collision(q) for _, q in others)  # no branch would have helped

        searched: list[list[float]] = []

        def spied(robot_, tcp_, yaws_, *args):
            searched.append(list(yaws_))
            return branch_solutions(robot_, tcp_, yaws_, *args)

        monkeypatch.setattr(place_module, "branch_solutions", spied)
        with robot.saved_state():
            poses, status, message = place_poses(robot, np.array([0.60, 0.0, floor]), None, settings, obstacles)
        assert poses is None and status is MotionStatus.IN_COLLISION and message == "place pose in collision"
        assert searched == [[]]


def test_the_arm_keeps_the_repick_slack_too_where_it_lets_go():
    """A post beside the hand, on the side the arm comes from, raised a little at a time until it is in the way: on
    the last stretch before the hand could not let go, the arm above the hand clears the post by its margin but not
    by its margin and the re-pick slack, and the hand may not let go there; with the slack on the hand alone it
    would have (a grasp a few millimetres off would bring the wrist within its margin)."""
    import pybullet as p

    from assistant.motion.place import PlaceSettings, hand_opens_free, place_poses

    world, robot = _held_world()
    with world:
        with robot.saved_state():
            poses, _, message = place_poses(robot, np.array([0.5, 0.0, TABLE_HEIGHT]), None,
                                            PlaceSettings(try_branches=False), [])
        assert poses is not None, message
        client, half = robot.client, 0.02
        with robot.saved_state():
            robot.set_configuration(poses.place)
            wrist = np.array(p.getLinkState(robot.body, robot.link_index["panda_link5"],
                                            physicsClientId=client)[0][:2])
        towards_arm = (wrist - poses.tcp[:2]) / np.linalg.norm(wrist - poses.tcp[:2])
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[half, half, 0.05], physicsClientId=client)
        post = p.createMultiBody(0, shape, basePosition=[2.0, 2.0, 0.0], physicsClientId=client)
        usual = PlaceSettings()
        hand_only = PlaceSettings(repick_slack=0.0, hand_margin=usual.hand_margin + usual.repick_slack)

        def lets_go(top: float, settings: PlaceSettings) -> bool:
            xy = poses.tcp[:2] + towards_arm * (0.1 + half)
            p.resetBasePositionAndOrientation(post, [*xy, top - 0.05], [0, 0, 0, 1], physicsClientId=client)
            with robot.saved_state():
                return hand_opens_free(robot, poses.place, poses.approach, poses.tcp, poses.yaw, 0.0, [post], settings)

        tops = np.arange(TABLE_HEIGHT + 0.10, TABLE_HEIGHT + 0.40, 0.002)
        assert lets_go(tops[0], usual)  # a low post is no obstacle
        decided = []
        for top in tops:
            if not lets_go(top, hand_only):
                break
            decided.append(not lets_go(top, usual))
        assert decided and not decided[0] and any(decided)


def test_a_place_comes_straight_down_in_one_ik_branch():
    """The approach pose is solved from the place pose; where that lands in another branch (a joint swung round,
    the hand not upright on the way down), the yaw is refused, as a pick refuses such a descent. Near the base,
    where the folded arm's approach often lands elsewhere, every place offered keeps each joint within the bound."""
    from assistant.motion.place import PlaceSettings, place_poses

    world, robot = _held_world()
    with world:
        usual = PlaceSettings()
        for x, y in ((0.55, -0.11), (0.5, 0.0), (0.6, 0.15)):
            with robot.saved_state():
                poses, status, message = place_poses(robot, np.array([x, y, TABLE_HEIGHT]), None, usual, [])
            assert poses is not None, message
            assert float(np.max(np.abs(poses.approach - poses.place))) <= usual.max_descent_joint
        with robot.saved_state():
            poses, status, message = place_poses(robot, np.array([0.5, 0.0, TABLE_HEIGHT]), None,
                                                 PlaceSettings(max_descent_joint=0.0, try_branches=False), [])
        assert poses is None and "the descent swings a joint" in message
