"""The hand's body above the fingers, as a box in the frame of a top-down grasp's TCP.

    hand = HandShape.of(robot)      # measured once per robot from its collision shapes
    hand.footprint(center, yaw)     # (4, 2) world outline of the body at a grasp
    hand.bottom                     # its lowest point above the TCP, metres

A finger is narrow and reaches down to the object; the body it hangs from is wide (the Panda's
hand is 20 cm across the closing direction) and starts some centimetres above the TCP. A
neighbour taller than that bottom meets the body long before it meets a finger: a can 11 cm
from a cube stops the hand that takes the cube, though the fingers clear it by 5 cm. The box is
measured from the robot's own collision shapes (the gripper links but the fingers, at a
top-down pose of yaw 0: the world-axis boxes of PyBullet are then boxes of the TCP frame), so
it holds for every profile.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as p

from assistant.motion.ik import solve_ik, top_down_pose
from assistant.motion.reach import reach_grid
from assistant.motion.robot import Robot
from assistant.perception.polygons import polygon_area
from assistant.scene.world import TABLE_HEIGHT

MEASURE_BELOW_HOME = (0.0, 0.1, 0.2)
"""How far below the home TCP (metres) a top-down pose to measure the hand at is looked for first."""
MEASURE_ABOVE_TABLE = 0.15
"""Then over the table's cells, nearest the robot's base first, this high above its top (metres)."""


@dataclass(frozen=True)
class HandShape:
    """The hand's body (the gripper links but the fingers) in the TCP frame of a top-down grasp."""

    x_range: tuple[float, float]
    """Along the TCP x axis (the fingers close along y), metres."""
    y_range: tuple[float, float]
    """Along the closing direction, metres."""
    bottom: float
    """Lowest point of the body above the TCP, metres."""

    @staticmethod
    def of(robot: Robot) -> HandShape:
        """Measured on `robot` at a top-down pose of yaw 0 at or below its home TCP position (its state is kept)."""
        kin = robot.kinematics
        fingers = set(robot.gripper)
        body_links = [link for link in sorted(robot.gripper_link_ids - fingers)  # frames without a shape: none
                      if p.getCollisionShapeData(robot.body, link, physicsClientId=robot.client)]
        if not body_links:
            return HandShape((0.0, 0.0), (0.0, 0.0), math.inf)
        with robot.saved_state():
            solution = None
            for position in _measuring_positions(robot):
                solution = solve_ik(kin, top_down_pose(position, 0.0), seeds=[kin.home, *kin.seeds])
                if solution.success:
                    break
            if solution is None or not solution.success:
                raise RuntimeError(f"{robot.profile.name}: no top-down pose over the table to measure the hand at")
            robot.set_configuration(solution.q)
            world_T_tcp = robot.world_T_tcp()
            tcp, rotation = world_T_tcp[:3, 3], world_T_tcp[:3, :3]
            corners = []
            for link in body_links:
                low, high = (np.asarray(v, float) for v in p.getAABB(robot.body, link, physicsClientId=robot.client))
                corners += [np.array([x, y, z]) for x in (low[0], high[0]) for y in (low[1], high[1])
                            for z in (low[2], high[2])]
        local = (np.stack(corners) - tcp) @ rotation  # rows: corners in the TCP frame
        world_z = np.stack(corners)[:, 2] - tcp[2]
        return HandShape((float(local[:, 0].min()), float(local[:, 0].max())),
                         (float(local[:, 1].min()), float(local[:, 1].max())), float(world_z.min()))

    def footprint(self, center: tuple[float, float] | np.ndarray, yaw: float) -> np.ndarray:
        """The body's outline on the table (4, 2), counter-clockwise, for a top-down grasp at `center` and `yaw`."""
        x_axis = np.array([math.cos(yaw), math.sin(yaw)])
        y_axis = np.array([math.sin(yaw), -math.cos(yaw)])  # the TCP's y: z points down (`top_down_pose`)
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        outline = np.array([np.asarray(center, float) + x * x_axis + y * y_axis for x, y in corners])
        return outline if polygon_area(outline) > 0 else outline[::-1]


def _measuring_positions(robot: Robot) -> Iterator[np.ndarray]:
    """TCP positions to try a top-down pose at: below the home TCP, then over the table's cells."""
    kin = robot.kinematics
    home_tcp = kin.world_T_tcp(kin.home)[:3, 3]
    for lower in MEASURE_BELOW_HOME:
        yield home_tcp - np.array([0.0, 0.0, lower])
    xs, ys = reach_grid()
    cells = np.array([(x, y) for x in xs[::2] for y in ys[::2]])
    base = kin.world_T_base[:2, 3]
    for x, y in cells[np.argsort(np.linalg.norm(cells - base, axis=1))][:40]:
        yield np.array([x, y, TABLE_HEIGHT + MEASURE_ABOVE_TABLE])
