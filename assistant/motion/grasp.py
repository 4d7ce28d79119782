"""Choose a top-down grasp from the perceived object: where the fingers go, how wide, at what yaw.

    target = grasp_target(perceived.require("can"), "cylinder", profile)   # TooBigToGraspError if it is
    target.center, target.tcp_z, target.width, target.yaws

Everything comes from the camera's scene model (`assistant.perception.scene_model`): the top
surface seen gives the centre and, for objects with corners, the yaw (the fingers close across
its narrower side); the seen outline gives the width a round object shows across the view (the
top band of a ball is only its crown); the height above the table plane gives how deep the
fingers go. The object's class (a detector's label, as the catalog gives it) only says whether
it is round, and whether its class is one a hand picks up at all (a bowl or a tray is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assistant.errors import AssistantError
from assistant.motion.profiles import RobotProfile
from assistant.perception.scene_model import PerceivedObject, TablePlane

ROUND = ("cylinder", "sphere", "round_container", "bottle")
"""Classes whose footprint does not depend on yaw: any yaw grasps them alike."""


class TooBigToGraspError(AssistantError):
    """The subject cannot be picked: its class is not one a hand lifts, or it is wider than the open gripper."""

    exit_code = 8


@dataclass(frozen=True)
class GraspSettings:
    grasp_depth: float = 0.025
    """Fingertip centre below the object's top, metres (at most half its height)."""
    min_tcp_height: float = 0.012
    """Lowest TCP height above the table plane (the fingertips must not touch it), metres."""
    clearance: float = 0.006
    """Free width the open fingers need beyond the object, metres (perception error, finger pads)."""
    approach_height: float = 0.10
    """Pre-grasp pose above the grasp pose, metres."""
    lift_height: float = 0.12
    """Lift above the grasp pose before the object is carried, metres."""


@dataclass(frozen=True)
class GraspTarget:
    """A top-down grasp of one perceived object."""

    name: str
    body: int
    """The detector's segment of the object (the contacts the hand feels are checked against it)."""
    center: tuple[float, float]
    tcp_z: float
    """TCP height of the grasp (world z)."""
    width: float
    """The object's extent across the fingers, metres."""
    height: float
    """Its top above the table, metres."""
    bottom_z: float
    """The table (or support) height under it: where it stood (world z)."""
    yaws: tuple[float, ...]
    """TCP yaws to try, best first (the fingers close along the TCP's y axis)."""


def _rect(outline: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Minimum-area rectangle of a 2-D outline: centre, narrow side, long side, angle of the long side."""
    import cv2

    origin = outline.mean(axis=0)
    (cx, cy), (a, b), angle = cv2.minAreaRect((outline - origin).astype(np.float32))
    angle = math.radians(angle)
    if a < b:  # cv2's first side lies at `angle`; the long side is the other one
        a, b, angle = b, a, angle + math.pi / 2
    return np.array([cx, cy]) + origin, float(b), float(a), angle


def grasp_target(obj: PerceivedObject, shape: str, profile: RobotProfile, plane: TablePlane,
                 settings: GraspSettings = GraspSettings(), graspable: bool = True) -> GraspTarget:
    """The grasp of `obj` (of catalog `shape`); a TooBigToGraspError naming it when the hand cannot take it."""
    if not graspable:
        raise TooBigToGraspError(f"the {obj.name} is not something the gripper can pick up; move something smaller")
    top = obj.top if len(obj.top) >= 3 else obj.seen_footprint
    center, top_narrow, _, long_angle = _rect(top)
    _, seen_narrow, seen_long, _ = _rect(obj.seen_footprint)
    if shape in ROUND:
        width = max(top_narrow, seen_long if shape == "sphere" else top_narrow)
        base = [i * math.pi / 4 for i in range(4)]
        yaws = tuple(y for b in base for y in (b, b - math.pi))
    else:
        width = max(top_narrow, seen_narrow)
        yaws = (long_angle, long_angle - math.pi, long_angle + math.pi / 2, long_angle - math.pi / 2)
    limit = profile.gripper_max_width - settings.clearance
    if width > limit:
        raise TooBigToGraspError(f"the {obj.name} is too big to grasp: {width * 100:.1f} cm across, the "
                                 f"{profile.name} gripper takes at most {limit * 100:.1f} cm")
    table_z = float(plane.z_at(center[None])[0])
    depth = obj.height / 2 if shape == "sphere" else min(settings.grasp_depth, obj.height / 2)
    tcp_z = max(obj.top_z - depth, table_z + settings.min_tcp_height)
    bottom = float(obj.top_z - obj.height)
    wrapped = tuple(math.atan2(math.sin(y), math.cos(y)) for y in yaws)
    return GraspTarget(obj.name, obj.segment, (float(center[0]), float(center[1])), float(tcp_z), float(width),
                       float(obj.height), bottom, wrapped)
