"""Placements that leave the objects around them graspable go first: the fingers and the hand's body, read from the
perceived scene and the robot's own shapes."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.hand import HandShape
from assistant.motion.profiles import get_profile
from assistant.perception.scene_model import PerceivedObject, PerceivedScene, TablePlane
from assistant.pipeline.neighbour_grasps import blocked_grasp, free_grasps, keep_grasps_first
from assistant.placement.sampler import PlacementCandidate

TABLE = 0.625
PLANE = TablePlane(np.array([0.0, 0.0, 1.0]), TABLE, 1000)
RADIUS, HEIGHT = 0.033, 0.12
"""A can: the object set down."""
HAND = HandShape((-0.035, 0.035), (-0.105, 0.105), 0.034)
"""The Panda's hand body as `HandShape.of` measures it (to the millimetre)."""


def _square(name: str, center, half_x: float, half_y: float, height: float) -> PerceivedObject:
    x, y = center
    outline = np.array([[x - half_x, y - half_y], [x + half_x, y - half_y], [x + half_x, y + half_y],
                        [x - half_x, y + half_y]])
    empty = np.zeros(0, int)
    return PerceivedObject(name, 7, empty, np.zeros((0, 3)), outline, outline, height, outline, TABLE + height, empty,
                           (128.0, 128.0, 128.0))


def _scene(*objects: PerceivedObject) -> PerceivedScene:
    return PerceivedScene(PLANE, {o.name: o for o in objects}, np.zeros((2, 2, 3)), np.zeros((2, 2), bool),
                          np.zeros((0, 2)), np.array([0.0, 0.0, 1.5]))


CUBE = _square("cube", (0.5, 0.0), 0.025, 0.025, 0.05)
TEDDY = _square("teddy bear", (0.5, 0.12), 0.06, 0.06, 0.15)
"""On the cube's +y side, 3.5 cm off: clear of the fingers closing along y, not of the hand's 20 cm wide body."""
SHAPES = {"cube": "box"}
"""The graspable classes: the teddy bear is none."""


def _grasps(*objects):
    return free_grasps(_scene(*objects), "can", SHAPES, get_profile("panda"), HAND)


def test_a_spot_that_takes_the_last_clear_grasp_of_a_neighbour_is_found():
    """The teddy bear leaves the cube only the grasps whose fingers close along x (the hand's body, 21 cm along
    the closing direction, would meet it). A can set down against the cube's -x side takes those at the fingers;
    one 12 cm off takes them at the body, which a flat domino there stays below; one 15 cm off on the -y side
    takes nothing."""
    grasps = _grasps(CUBE, TEDDY)
    assert set(grasps) == {"cube"} and 0 < len(grasps["cube"].yaws) < len(grasps["cube"].target.yaws)
    assert blocked_grasp(grasps, (0.5 - 0.025 - 0.005 - RADIUS, 0.0), RADIUS, TABLE + HEIGHT, HAND) == "cube"
    assert blocked_grasp(grasps, (0.5 - 0.12, 0.0), RADIUS, TABLE + HEIGHT, HAND) == "cube"
    assert blocked_grasp(grasps, (0.5 - 0.12, 0.0), RADIUS, TABLE + 0.012, HAND) is None
    assert blocked_grasp(grasps, (0.5, -0.15), RADIUS, TABLE + HEIGHT, HAND) is None
    alone = _grasps(CUBE)
    assert blocked_grasp(alone, (0.5 - 0.12, 0.0), RADIUS, TABLE + HEIGHT, HAND) is None  # the y grasps stay clear
    assert _grasps(TEDDY) == {}


def test_candidates_that_block_a_grasp_go_last_in_their_drawn_order():
    blocking = PlacementCandidate((1, 1), (0.5 - 0.12, 0.0, TABLE), 0.9)
    clear, clearer = (PlacementCandidate((2, 2), (0.5, -0.15, TABLE), 0.5),
                      PlacementCandidate((3, 3), (0.3, -0.2, TABLE), 0.2))
    ordered = keep_grasps_first([blocking, clear, clearer], _grasps(CUBE, TEDDY), RADIUS, HEIGHT, HAND)
    assert ordered == [clear, clearer, blocking]


@pytest.mark.parametrize("robot, across", [("panda", 0.20), ("pr2", 0.11)])
def test_the_hand_body_is_measured_from_the_robots_own_shapes(robot, across):
    """The gripper links but the fingers, at a top-down pose: the Panda's hand is 20-21 cm across the closing
    direction and starts above the TCP; the PR2's palm is narrower."""
    from assistant.motion.planning_scene import PlanningScene

    with PlanningScene(get_profile(robot)) as planning:
        hand = HandShape.of(planning.robot)
    width = hand.y_range[1] - hand.y_range[0]
    assert across <= width <= across + 0.02 and hand.bottom > 0.02
    outline = hand.footprint((0.5, 0.0), 0.0)
    assert np.ptp(outline[:, 1]) == pytest.approx(width) and np.ptp(outline[:, 0]) < width
