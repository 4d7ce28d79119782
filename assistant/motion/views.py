"""Does the robot hide the workspace from the camera? (the home-pose check, with a real render).

A robot pixel hides the workspace when the line of sight through that pixel, continued beyond
the robot surface it shows, passes through the workspace box (`WORKSPACE` from the table top up
to `height`): the robot stands between the camera and something on the workspace. A robot seen
behind or beside the workspace hides nothing.
"""

from __future__ import annotations

import numpy as np

from assistant.perception.projection import pixels_to_world
from assistant.scene.camera import Observation
from assistant.scene.world import TABLE_HEIGHT, WORKSPACE


def workspace_box(height: float = 0.15, slack: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners of the workspace box, metres."""
    (x0, x1), (y0, y1) = WORKSPACE
    return (np.array([x0 - slack, y0 - slack, TABLE_HEIGHT]),
            np.array([x1 + slack, y1 + slack, TABLE_HEIGHT + height]))


def segments_cross_box(starts: np.ndarray, ends: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """For segments starts[i] -> ends[i] (N, 3): does each one pass through the axis-aligned box? (slab test)"""
    start = np.asarray(starts, float)
    direction = np.asarray(ends, float) - start
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lower - start) / direction
        t1 = (upper - start) / direction
    near = np.where(np.isnan(t0), -np.inf, np.minimum(t0, t1))
    far = np.where(np.isnan(t1), np.inf, np.maximum(t0, t1))
    # a zero direction component: inside the slab means no constraint, outside means no hit
    flat = direction == 0
    outside = flat & ((start < lower) | (start > upper))
    near = np.where(flat, -np.inf, near)
    far = np.where(flat, np.inf, far)
    enter = np.maximum(near.max(axis=1), 0.0)
    leave = np.minimum(far.min(axis=1), 1.0)
    return (enter <= leave) & ~outside.any(axis=1)


def occluding_pixels(observation: Observation, robot_body: int, *, height: float = 0.15, slack: float = 0.0) -> np.ndarray:
    """Boolean (H, W): robot pixels whose line of sight crosses the workspace box."""
    robot = observation.segmentation == robot_body
    mask = np.zeros(robot.shape, bool)
    if not robot.any():
        return mask
    v, u = np.nonzero(robot)
    points = pixels_to_world(u, v, observation.depth[v, u], observation.intrinsics, observation.world_T_camera)
    lower, upper = workspace_box(height, slack)
    camera = observation.world_T_camera[:3, 3]
    beyond = camera + (points - camera) * 20.0  # the line of sight continued far behind the robot surface
    hits = segments_cross_box(points, beyond, lower, upper)
    mask[v[hits], u[hits]] = True
    return mask


def occluded_fraction(observation: Observation, robot_body: int, **box) -> float:
    """Fraction of the image's pixels where the robot hides the workspace (0 for a clear view)."""
    return float(occluding_pixels(observation, robot_body, **box).mean())
