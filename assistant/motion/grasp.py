"""Choose a top-down grasp from the perceived object: where the fingers go, how wide, at what yaw.

    target = grasp_target(perceived.require("can"), "cylinder", profile, plane,   # TooBigToGraspError if it is
                          neighbours=perceived.obstacles(exclude=("can",)))
    target.center, target.tcp_z, target.width, target.opening, target.yaws

Everything comes from the camera's scene model (`assistant.perception.scene_model`): the top
surface seen gives the centre and, for objects with corners, the yaw (the fingers close across
its narrower side); the seen outline gives the width a round object shows across the view (the
top band of a ball is only its crown); the height above the table plane gives how deep the
fingers go. The other objects' perceived footprints rank the yaws: the one whose open fingers
come down farthest from a neighbour first. The object's class (a detector's label, as the catalog gives it) only says whether
it is round, and whether its class is one a hand picks up at all (a bowl or a tray is not).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
    min_tcp_height: float = 0.015
    """Lowest TCP height above the table plane, metres: the Panda's fingertips reach 1.05 cm below its TCP, so
    they stay 4.5 mm above the table (the pick's descent keeps `PickSettings.table_margin`, 3 mm, from it)."""
    clearance: float = 0.006
    """Free width the open fingers need beyond the object, metres (perception error, finger pads)."""
    open_margin: float = 0.015
    """The fingers open this much wider than the object on each side (not wider than the gripper opens), metres:
    no wider than they must, so that they come down clear of a neighbour."""
    finger_pad: float = 0.01
    """Half the thickness of a finger across the closing direction, metres (for the clearance of a yaw)."""
    clear_enough: float = 0.02
    """A yaw whose open fingers stay this far from every perceived neighbour keeps its rank; closer ones go last."""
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
    """Its top above what it stands on (the table, or its `support`), metres."""
    bottom_z: float
    """The table (or support) height under it: where it stood (world z)."""
    yaws: tuple[float, ...]
    """TCP yaws to try, best first (the fingers close along the TCP's y axis)."""
    opening: float = 0.0
    """How wide the fingers open for the descent, metres."""
    clearances: tuple[float, ...] = ()
    """Per yaw: the gap between the open fingers and the nearest perceived neighbour, metres (inf: none)."""
    support: str | None = None
    """The object it stands on, as seen (None: the table); the fingers may come as close to it as to the table."""


def _rect(outline: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Minimum-area rectangle of a 2-D outline: centre, narrow side, long side, angle of the long side."""
    import cv2

    origin = outline.mean(axis=0)
    (cx, cy), (a, b), angle = cv2.minAreaRect((outline - origin).astype(np.float32))
    angle = math.radians(angle)
    if a < b:  # cv2's first side lies at `angle`; the long side is the other one
        a, b, angle = b, a, angle + math.pi / 2
    return np.array([cx, cy]) + origin, float(b), float(a), angle


def _distance_to_polygon(point: np.ndarray, polygon: np.ndarray) -> float:
    """Distance from a 2-D point to a convex CCW polygon (0 inside)."""
    import cv2

    signed = cv2.pointPolygonTest(polygon.astype(np.float32).reshape(-1, 1, 2), (float(point[0]), float(point[1])), True)
    return max(0.0, -float(signed))


def finger_clearance(center: np.ndarray, yaw: float, opening: float, neighbours: Sequence[np.ndarray],
                     pad: float = 0.01) -> float:
    """Gap between the fingers of a top-down grasp at `yaw` (open `opening` wide) and the nearest neighbour footprint.

    The fingers close along the TCP's y axis, (sin yaw, -cos yaw) in the world; each finger is taken
    as its outer face, `pad` beyond the opening. Metres; inf when there is no neighbour.
    """
    across = np.array([math.sin(yaw), -math.cos(yaw)])
    fingers = [center + side * (opening / 2 + pad) * across for side in (1.0, -1.0)]
    gaps = [_distance_to_polygon(f, n) for n in neighbours if len(n) >= 3 for f in fingers]
    return min(gaps, default=math.inf)


def grasp_target(obj: PerceivedObject, shape: str, profile: RobotProfile, plane: TablePlane,
                 settings: GraspSettings = GraspSettings(), graspable: bool = True,
                 neighbours: Sequence[PerceivedObject] = ()) -> GraspTarget:
    """The grasp of `obj` (of catalog `shape`); a TooBigToGraspError naming it when the hand cannot take it.

    `neighbours`: the other perceived objects. Their footprints rank the yaws: those whose open
    fingers clear every neighbour by `clear_enough` in their order, then the others, the widest
    gap first. The one the object stands on (its footprint under the object's middle, its top at
    the object's foot) is its `support`: the fingers stop `min_tcp_height` above that, not above
    the table."""
    if not graspable:
        raise TooBigToGraspError(f"the {obj.name} is not something the gripper can pick up; move something smaller")
    top = obj.top if len(obj.top) >= 3 else obj.seen_footprint
    center, top_narrow, top_long, long_angle = _rect(top)
    _, seen_narrow, seen_long, _ = _rect(obj.seen_footprint)
    limit = profile.gripper_max_width - settings.clearance
    if shape in ROUND:
        width = max(top_narrow, seen_long if shape == "sphere" else top_narrow)
        base = [i * math.pi / 4 for i in range(4)]
        yaws = [y for b in base for y in (b, b - math.pi)]
    else:
        width = max(top_narrow, seen_narrow)
        yaws = [long_angle, long_angle - math.pi]
        if max(top_long, seen_long) <= limit:  # across the long side too, when that fits between the fingers
            yaws += [long_angle + math.pi / 2, long_angle - math.pi / 2]
    if width > limit:
        raise TooBigToGraspError(f"the {obj.name} is too big to grasp: {width * 100:.1f} cm across, the "
                                 f"{profile.name} gripper takes at most {limit * 100:.1f} cm")
    opening = min(profile.gripper_max_width, width + 2 * settings.open_margin)
    table_z = float(plane.z_at(center[None])[0])
    foot = float(np.percentile(obj.points[:, 2], 1.0)) if len(obj.points) else float(obj.top_z - obj.height)
    support = next((n for n in neighbours if len(n.footprint) >= 3 and n.top_z <= foot + 0.02 and n.top_z > table_z
                    + 0.005 and _distance_to_polygon(center, n.footprint) == 0.0), None)
    under = max(table_z, support.top_z) if support is not None else table_z
    height = obj.top_z - under
    depth = height / 2 if shape == "sphere" else min(settings.grasp_depth, height / 2)
    tcp_z = max(obj.top_z - depth, under + settings.min_tcp_height)
    bottom = float(under)
    wrapped = [math.atan2(math.sin(y), math.cos(y)) for y in yaws]
    around = [n.footprint for n in neighbours if n is not support]
    gaps = {y: finger_clearance(center, y, opening, around, settings.finger_pad) for y in wrapped}
    # yaws whose fingers clear every neighbour well keep their order (across the narrow side first); then the rest,
    # the widest gap first
    ranked = sorted(wrapped, key=lambda y: (0.0, 0.0) if gaps[y] >= settings.clear_enough else (1.0, -gaps[y]))
    return GraspTarget(obj.name, obj.segment, (float(center[0]), float(center[1])), float(tcp_z), float(width),
                       float(height), bottom, tuple(ranked), float(opening),
                       tuple(round(gaps[y], 4) for y in ranked), support.name if support is not None else None)
