"""Builders that turn a catalog entry into a PyBullet body.

Every builder puts the body's origin at the centre of the object's upright bounding box, so a
body pose plus the catalog size fully describes its box (no engine-specific AABB margins).
Containers are compounds of a floor and walls; meshes come from pybullet_data, rotated to stand
up and scaled to the catalog size.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from assistant.scene.bullet import p
import pybullet_data

from assistant.scene.catalog import ObjectType

_UPRIGHT_RPY = (math.pi / 2, 0.0, 0.0)
"""Most pybullet_data meshes are modelled y-up; this turns them z-up."""

_MESH_FRAMES: dict[str, tuple[str, str, tuple[float, float, float], bool]] = {
    # asset: (visual obj, collision obj, rpy that makes it stand up, stretch to size per axis)
    "duck_vhacd.urdf": ("duck.obj", "duck_vhacd.obj", _UPRIGHT_RPY, False),
    "teddy_vhacd.urdf": ("teddy2_VHACD_CHs.obj", "teddy2_VHACD_CHs.obj", (0.0, 0.0, 0.0), False),  # lies back, settles ~25 deg tilted
    "bunny.obj": ("bunny.obj", "bunny.obj", _UPRIGHT_RPY, False),
    "torus/torus_textured.obj": ("torus/torus_textured.obj", "torus/torus_textured.obj", _UPRIGHT_RPY, False),
    "lego/lego.urdf": ("lego/lego.obj", "lego/lego.obj", _UPRIGHT_RPY, False),
    "domino/domino.urdf": ("domino/domino.obj", "domino/domino.obj", _UPRIGHT_RPY, True),
    "jenga/jenga.urdf": ("jenga/jenga.obj", "jenga/jenga.obj", (0.0, 0.0, 0.0), True),
}


@dataclass(frozen=True)
class Part:
    """One primitive of a compound body, placed in the body frame."""

    kind: int  # p.GEOM_BOX, p.GEOM_CYLINDER, p.GEOM_SPHERE
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    length: float = 0.0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0


def build_body(otype: ObjectType, position, orientation, client: int) -> int:
    """Create the body of `otype` at a pose; returns the PyBullet body id."""
    builder = BUILDERS[otype.shape]
    collision, visual = builder(otype, client)
    body = p.createMultiBody(
        baseMass=otype.mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=list(position),
        baseOrientation=list(orientation),
        physicsClientId=client,
    )
    p.changeDynamics(
        body, -1, lateralFriction=0.9, rollingFriction=0.002, spinningFriction=0.002,
        linearDamping=0.2, angularDamping=0.4, physicsClientId=client,
    )
    return body


def _compound(parts: list[Part], client: int) -> tuple[int, int]:
    kinds = [part.kind for part in parts]
    kwargs = dict(
        shapeTypes=kinds,
        radii=[part.radius for part in parts],
        halfExtents=[list(part.half_extents) for part in parts],
        lengths=[part.length for part in parts],
        physicsClientId=client,
    )
    orientations = [list(p.getQuaternionFromEuler((0, 0, part.yaw))) for part in parts]
    positions = [list(part.position) for part in parts]
    collision = p.createCollisionShapeArray(collisionFramePositions=positions, collisionFrameOrientations=orientations, **kwargs)
    visual = p.createVisualShapeArray(visualFramePositions=positions, visualFrameOrientations=orientations, **kwargs)
    return collision, visual


def _box(otype: ObjectType, client: int) -> tuple[int, int]:
    half = [s / 2 for s in otype.size]
    return (
        p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client),
        p.createVisualShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client),
    )


def _cylinder(otype: ObjectType, client: int) -> tuple[int, int]:
    radius, height = otype.size[0] / 2, otype.size[2]
    return (
        p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=client),
        p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, physicsClientId=client),
    )


def _sphere(otype: ObjectType, client: int) -> tuple[int, int]:
    radius = otype.size[0] / 2
    return (
        p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client),
        p.createVisualShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client),
    )


def _open_box(otype: ObjectType, client: int) -> tuple[int, int]:
    x, y, z = otype.size
    w = otype.wall
    parts = [
        Part(p.GEOM_BOX, half_extents=(x / 2, y / 2, w / 2), position=(0, 0, -z / 2 + w / 2)),
        Part(p.GEOM_BOX, half_extents=(w / 2, y / 2, z / 2), position=(x / 2 - w / 2, 0, 0)),
        Part(p.GEOM_BOX, half_extents=(w / 2, y / 2, z / 2), position=(-x / 2 + w / 2, 0, 0)),
        Part(p.GEOM_BOX, half_extents=(x / 2 - w, w / 2, z / 2), position=(0, y / 2 - w / 2, 0)),
        Part(p.GEOM_BOX, half_extents=(x / 2 - w, w / 2, z / 2), position=(0, -y / 2 + w / 2, 0)),
    ]
    return _compound(parts, client)


def _round_container(otype: ObjectType, client: int, segments: int = 14) -> tuple[int, int]:
    """A floor disc and a ring of wall slabs (bowl, pot, mug); a mug adds a handle."""
    x, _, z = otype.size
    w = otype.wall
    radius = x / 2
    chord = 2 * radius * math.tan(math.pi / segments) * 1.05
    parts = [Part(p.GEOM_CYLINDER, radius=radius - w / 2, length=w, position=(0, 0, -z / 2 + w / 2))]
    for i in range(segments):
        angle = 2 * math.pi * i / segments
        r = radius - w / 2
        parts.append(Part(p.GEOM_BOX, half_extents=(w / 2, chord / 2, z / 2),
                          position=(r * math.cos(angle), r * math.sin(angle), 0), yaw=angle))
    if otype.params.get("handle"):
        parts.append(Part(p.GEOM_BOX, half_extents=(0.012, 0.006, z * 0.3), position=(radius + 0.008, 0, 0)))
    return _compound(parts, client)


def _bottle(otype: ObjectType, client: int) -> tuple[int, int]:
    x, _, z = otype.size
    neck_height = z * otype.params.get("neck_ratio", 0.3)
    body_height = z - neck_height
    parts = [
        Part(p.GEOM_CYLINDER, radius=x / 2, length=body_height, position=(0, 0, -z / 2 + body_height / 2)),
        Part(p.GEOM_CYLINDER, radius=x / 2 * otype.params.get("neck_width", 0.4), length=neck_height,
             position=(0, 0, z / 2 - neck_height / 2)),
    ]
    return _compound(parts, client)


def _pyramid(otype: ObjectType, client: int) -> tuple[int, int]:
    x, y, z = otype.size
    vertices = [[-x / 2, -y / 2, -z / 2], [x / 2, -y / 2, -z / 2], [x / 2, y / 2, -z / 2], [-x / 2, y / 2, -z / 2],
                [0, 0, z / 2]]
    indices = [0, 2, 1, 0, 3, 2, 0, 1, 4, 1, 2, 4, 2, 3, 4, 3, 0, 4]
    return (
        p.createCollisionShape(p.GEOM_MESH, vertices=vertices, physicsClientId=client),
        p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, physicsClientId=client),
    )


@lru_cache(maxsize=None)
def _obj_bounds(relative_path: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Vertex bounds of a pybullet_data OBJ file (read once per process; files never change)."""
    path = Path(pybullet_data.getDataPath()) / relative_path
    vertices = np.array(
        [[float(v) for v in line.split()[1:4]] for line in path.read_text().splitlines() if line.startswith("v ")]
    )
    return tuple(vertices.min(axis=0)), tuple(vertices.max(axis=0))


def mesh_frame(otype: ObjectType) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(scale (3,), frame position (3,), frame quaternion (4,)) that centre and size a mesh."""
    _, collision_file, rpy, stretch = _MESH_FRAMES[otype.asset]
    lo, hi = (np.asarray(b) for b in _obj_bounds(collision_file))
    rotation = np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)
    native = np.abs(rotation) @ (hi - lo)  # extents after standing it up
    target = np.asarray(otype.size, float)
    if stretch:
        scale_up = target / np.maximum(native, 1e-9)
        scale = np.abs(rotation.T) @ scale_up  # per-axis scale in the mesh's own axes
    else:
        s = float(max(target[0], target[1]) / max(native[0], native[1]))
        scale = np.full(3, s)
    center_mesh = (hi + lo) / 2 * scale
    position = -(rotation @ center_mesh)
    return scale, position, np.asarray(p.getQuaternionFromEuler(rpy))


def mesh_extents(otype: ObjectType) -> np.ndarray:
    """Full extents (x, y, z) of a mesh object after standing it up and scaling it."""
    _, collision_file, rpy, _ = _MESH_FRAMES[otype.asset]
    lo, hi = (np.asarray(b) for b in _obj_bounds(collision_file))
    scale, _, _ = mesh_frame(otype)
    rotation = np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)
    return np.abs(rotation) @ ((hi - lo) * scale)


def _mesh(otype: ObjectType, client: int) -> tuple[int, int]:
    visual_file, collision_file, _, _ = _MESH_FRAMES[otype.asset]
    scale, position, orientation = mesh_frame(otype)
    root = Path(pybullet_data.getDataPath())
    collision = p.createCollisionShape(
        p.GEOM_MESH, fileName=str(root / collision_file), meshScale=list(scale),
        collisionFramePosition=list(position), collisionFrameOrientation=list(orientation), physicsClientId=client,
    )
    visual = p.createVisualShape(
        p.GEOM_MESH, fileName=str(root / visual_file), meshScale=list(scale),
        visualFramePosition=list(position), visualFrameOrientation=list(orientation), physicsClientId=client,
    )
    return collision, visual


BUILDERS: dict[str, Callable[[ObjectType, int], tuple[int, int]]] = {
    "box": _box,
    "cylinder": _cylinder,
    "sphere": _sphere,
    "open_box": _open_box,
    "round_container": _round_container,
    "bottle": _bottle,
    "pyramid": _pyramid,
    "mesh": _mesh,
}


def body_extents(otype: ObjectType) -> np.ndarray:
    """Full upright extents of the body a builder makes (meshes keep their proportions)."""
    if otype.shape == "mesh":
        return mesh_extents(otype)
    return np.asarray(otype.size, float)
