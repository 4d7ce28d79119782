"""Placements that leave the objects around them graspable, tried before those that do not.

    grasps = free_grasps(scene, held="can", shapes=shapes, profile=profile, hand=HandShape.of(robot))
    candidates = keep_grasps_first(candidates, grasps, radius, height, hand)

A session picks objects again. A can set down to the left of a cube whose right a teddy bear
takes leaves no yaw at which the hand fits round the cube, and the next "put the cube ..."
fails `grasp_ik: in_collision`. So each candidate spot is taken as a disc of the held object's
radius and height, and for every graspable object near it the grasps the camera allows
(`grasp_target`: its yaws, where its fingers go) are looked at with and without the disc: the
fingers (`finger_clearance`) and the body of the hand above them (`HandShape`, 20 cm wide on a
Panda, which meets a tall neighbour long before a finger does) must each keep `NEEDED_GAP` from
everything. A candidate that takes away an object's last such grasp goes behind the others, in
the drawn order; none is dropped (a person may ask for "right next to the cube" on a crowded
table, and it is still tried). Everything is read from the perceived scene and the detector's
classes, as a pick reads it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from assistant.motion.grasp import GraspSettings, GraspTarget, TooBigToGraspError, finger_clearance, grasp_target
from assistant.motion.hand import HandShape
from assistant.motion.profiles import RobotProfile
from assistant.perception.polygons import convex_gap
from assistant.perception.scene_model import PerceivedScene
from assistant.placement.sampler import PlacementCandidate

NEEDED_GAP = 0.01
"""The gap to everything around that a grasp needs, metres: the pick's hand margin (5 mm) and the re-pick slack
(5 mm) of `PlaceSettings`."""
NEAR = 0.2
"""Objects whose grasp centre lies farther than this from a candidate spot (metres) are not looked at: no part of
the hand reaches that far round them."""


@dataclass(frozen=True)
class Obstacle:
    """What a hand must keep clear of: an outline on the table and its top (world z)."""

    outline: np.ndarray
    top_z: float


def disc(center: Sequence[float], radius: float, sides: int = 16) -> np.ndarray:
    """A counter-clockwise polygon (sides, 2) round `center`: the footprint of the object set down there."""
    angles = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
    return np.stack([center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles)], axis=1)


def grasp_clear(target: GraspTarget, yaw: float, obstacles: Sequence[Obstacle], hand: HandShape,
                settings: GraspSettings = GraspSettings(), needed: float = NEEDED_GAP) -> bool:
    """Do the open fingers and the hand's body at this grasp keep `needed` from every obstacle? The body only
    meets those whose top reaches above its bottom."""
    center = np.asarray(target.center)
    if finger_clearance(center, yaw, target.opening, [o.outline for o in obstacles], settings.finger_pad) < needed:
        return False
    body_bottom = target.tcp_z + hand.bottom
    body = hand.footprint(center, yaw)
    return all(convex_gap(body, o.outline) >= needed for o in obstacles if o.top_z > body_bottom - needed)


@dataclass(frozen=True)
class FreeGrasp:
    """A graspable object's grasp and the yaws at which it is clear of everything now."""

    target: GraspTarget
    yaws: tuple[float, ...]


def free_grasps(scene: PerceivedScene, held: str, shapes: Mapping[str, str], profile: RobotProfile, hand: HandShape,
                settings: GraspSettings = GraspSettings()) -> dict[str, FreeGrasp]:
    """Each graspable object's grasp (`grasp_target`, against the perceived neighbours but the held one), for the
    objects that have a yaw clear of everything now (`grasp_clear`).

    `shapes`: the catalog shape of each graspable object's class (the detector's knowledge); objects not in it
    (not graspable) and the held one are left out."""
    found = {}
    for name, obj in scene.objects.items():
        if name == held or name not in shapes or len(obj.footprint) < 3:
            continue
        neighbours = scene.obstacles(exclude=(name, held))
        try:
            target = grasp_target(obj, shapes[name], profile, scene.plane, settings, neighbours=neighbours)
        except TooBigToGraspError:
            continue
        around = [Obstacle(n.footprint, n.top_z) for n in neighbours
                  if len(n.footprint) >= 3 and n.name != target.support]
        yaws = tuple(yaw for yaw in target.yaws if grasp_clear(target, yaw, around, hand, settings))
        if yaws:
            found[name] = FreeGrasp(target, yaws)
    return found


def blocked_grasp(grasps: Mapping[str, FreeGrasp], spot: Sequence[float], radius: float, top_z: float,
                  hand: HandShape) -> str | None:
    """The object (of `free_grasps`) whose every clear yaw the held object set down at `spot` (its footprint
    radius, its top at `top_z`) would block, or None."""
    placed = [Obstacle(disc(spot, radius), top_z)]
    for name, grasp in grasps.items():
        center = grasp.target.center
        if math.hypot(center[0] - spot[0], center[1] - spot[1]) > NEAR:
            continue
        if not any(grasp_clear(grasp.target, yaw, placed, hand) for yaw in grasp.yaws):
            return name
    return None


def keep_grasps_first(candidates: Sequence[PlacementCandidate], grasps: Mapping[str, FreeGrasp], radius: float,
                      height: float, hand: HandShape) -> list[PlacementCandidate]:
    """`candidates`, those that leave every nearby object a clear grasp first, each group in its drawn order
    (`height`: the held object's, above the candidate's point)."""
    keeps, blocks = [], []
    for candidate in candidates:
        x, y, z = candidate.point
        (blocks if blocked_grasp(grasps, (x, y), radius, z + height, hand) else keeps).append(candidate)
    return keeps + blocks
