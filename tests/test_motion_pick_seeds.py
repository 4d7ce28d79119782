"""A pick of an object the arm put down starts its IK where the arm let go of it: the branch that fitted there; and
its descent keeps to the vertical line."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.ik import same_branch, solve_ik, top_down_pose
from assistant.motion.pick import PickSettings, _branches
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Kinematics
from assistant.scene.world import TABLE_HEIGHT


@pytest.fixture(scope="module")
def panda() -> Kinematics:
    return Kinematics(get_profile("panda"))


def test_the_arm_that_put_an_object_down_is_the_first_branch_tried(panda):
    """Two IK branches reach one grasp pose; without a hint the search starts in the one nearest home, with the
    configuration that let go of the object it starts in that one."""
    settings = PickSettings()
    grasp = top_down_pose(np.array([0.55, 0.25, TABLE_HEIGHT + 0.04]), 0.4)
    branches = list(_branches(panda, grasp, panda.home, settings))
    assert len(branches) >= 2, "the pose should be reachable in more than one branch"
    usual, other = branches[0], next(q for q in branches[1:] if not same_branch(q, branches[0]))
    # where it let go: the other branch, 1 cm higher (the release clearance)
    let_go = solve_ik(panda, top_down_pose(np.array([0.55, 0.25, TABLE_HEIGHT + 0.05]), 0.4), seeds=[other],
                      settings=settings.ik)
    assert let_go.success and same_branch(let_go.q, other)
    hinted = next(_branches(panda, grasp, panda.home, settings, hints=(let_go.q,)))
    assert same_branch(hinted, other) and not same_branch(hinted, usual)


def test_a_grasp_yaw_near_the_hand_that_let_go_is_taken_as_that_hands():
    """The camera sees the domino's long side 6 degrees off; the grasp across it is taken at the yaw that let go
    of it; yaws farther from any hint stay as perceived."""
    import math

    from assistant.motion.pick import hinted_yaws

    seen = (math.radians(96.0), math.radians(-84.0), math.radians(6.0), math.radians(-174.0))
    taken = hinted_yaws(seen, [math.radians(90.0)])
    assert taken[0] == pytest.approx(math.radians(90.0)) and taken[1:] == seen[1:]
    assert hinted_yaws(seen, []) == seen
    assert hinted_yaws(seen, [math.radians(-90.0) + 2 * math.pi])[1] == pytest.approx(3 * math.pi / 2)


def test_the_descent_keeps_the_tcp_on_the_vertical_line(panda):
    """A 10 cm descent to a grasp near the base: the waypoints of `straight_line` hold the TCP within a millimetre
    of the vertical through the grasp at every waypoint, and the joint moves between them (1 cm apart) stray no
    more than 2 mm, where one joint-space move from the top can swing it centimetres aside."""
    import math

    from assistant.motion.ik import solve_ik, top_down_pose
    from assistant.motion.pick import PickSettings, straight_line

    kin = panda
    for x, y, yaw in ((0.5235, -0.0016, 0.0), (0.45, 0.2, math.pi / 4), (0.6, -0.25, -math.pi / 2)):
        bottom, top = np.array([x, y, 0.7288]), np.array([x, y, 0.8288])
        above = solve_ik(kin, top_down_pose(top, yaw), seeds=[kin.home, *kin.seeds])
        assert above.success
        line = straight_line(kin, above.q, top, bottom, yaw, PickSettings())
        assert line is not None and len(line) == 11

        def aside(q: np.ndarray) -> float:
            tcp = kin.world_T_tcp(q)[:3, 3]
            return float(np.hypot(tcp[0] - x, tcp[1] - y))

        assert max(aside(q) for q in line) < 1e-3
        between = [a + t * (b - a) for a, b in zip(line[:-1], line[1:]) for t in np.linspace(0, 1, 5)]
        assert max(aside(q) for q in between) < 2e-3
        assert abs(kin.world_T_tcp(line[-1])[2, 3] - bottom[2]) < 1e-3
