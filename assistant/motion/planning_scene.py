"""The planning scene: a collision world built from the perceived scene, as MoveIt builds one from an octomap.

    planning = PlanningScene(profile, held=HeldShape("mug", otype))   # its own PyBullet DIRECT client
    planning.update(perceived_scene, exclude=("mug",))                  # obstacles from the frame
    place(world, robot, "mug", target, planning=planning)               # checks collisions in it

The physics world stays the truth that executes and is rated; the planner never looks at its
bodies. The planning scene holds three kinds of geometry:

- **the robot's own links, exact**: the same URDF, loaded into the planning client (`robot`, a
  `Robot` standing in a `CollisionWorld`), set to the real arm's joint angles before each check;
- **the held object, exact**: the robot knows what it was handed (its catalog type and size); it
  hangs from the tool exactly as in the physics world (`Robot.hold` computes the same grasp);
- **everything else, perceived**: the table as a slab under the seen part of the fitted plane;
  each object as a convex prism, its conservative footprint extruded from the plane to its
  height; containers as a floor prism up to the lowest interior point seen and one wall prism
  per edge of the opening, the footprint beyond that edge up to the rim, so the hand can reach
  in (`container_prisms`: all inside the footprint). The floor is the plane the robot stands on
  (its own mount, z = 0).

Prisms, not voxels: one convex body per object keeps a collision check as cheap as the exact
world's (one `getClosestPoints` per obstacle and link), and a prism of the conservative
footprint covers what a voxel grid of the seen points would leave open behind the object.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from assistant.errors import SimulationError
from assistant.motion.profiles import RobotProfile
from assistant.motion.robot import Robot
from assistant.perception.polygons import clip_polygon, polygon_area, shrink_polygon, simplify_convex
from assistant.perception.scene_model import PerceivedObject, PerceivedScene
from assistant.scene.assets import body_extents, build_body
from assistant.scene.bullet import p
from assistant.scene.catalog import ObjectType
from assistant.scene.world import ObjectHandle

TABLE_THICKNESS = 0.04
"""Metres of slab under the perceived table plane (the arm never goes below the top anyway)."""
SIMPLIFY = 0.002
"""Metres: outlines are simplified (inside the original hull) before they become shapes."""
HULL_MARGIN = 0.001
"""Metres: PyBullet's collision margin around a convex mesh shape (`createCollisionShape(GEOM_MESH, vertices=...)`),
which distance queries include: built from the outline itself, every perceived prism (a container's walls, the
table's top) was that much larger than the camera saw it."""


@dataclass(frozen=True)
class HeldShape:
    """The object in the gripper as the robot knows it: its name and (scaled) catalog type."""

    name: str
    otype: ObjectType


@dataclass(frozen=True)
class PlanningSceneReport:
    """What one `update` built, and how long it took."""

    obstacles: int
    seconds: float


class CollisionWorld:
    """A PyBullet DIRECT client with what a `Robot` needs of a world: `client`, `objects`, `floor`, `table`.

    `objects` holds the held object's exact copy and the perceived obstacles (as `ObjectHandle`s,
    so `world_obstacles` lists them like the physics world's bodies).
    """

    def __init__(self) -> None:
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise SimulationError("could not start a PyBullet client for the planning scene")
        self.objects: dict[str, ObjectHandle] = {}
        floor_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        self.floor = p.createMultiBody(0, floor_shape, -1, [0, 0, 0], physicsClientId=self.client)
        self.table = -1

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(physicsClientId=self.client)
            self.client = -1


def _prism_vertices(outline: np.ndarray, bottom: float, top: float) -> list[list[float]]:
    """The vertices of a convex mesh shape whose collision surface is the prism `outline` x [bottom, top].

    PyBullet grows a convex mesh shape by its collision margin (`HULL_MARGIN`: every distance query meets the hull of
    the vertices dilated by it), so the vertices lie that far inside the outline, the bottom and the top; the surface
    is then the prism's own, its edges rounded by the margin. A prism thinner than two margins keeps its outline (or
    its middle height): there it stays the margin wider, on the safe side.
    """
    inner = shrink_polygon(outline, HULL_MARGIN)
    if len(inner) < 3:
        inner = outline
    middle = 0.5 * (bottom + top)
    low, high = min(bottom + HULL_MARGIN, middle), max(top - HULL_MARGIN, middle)
    return [[float(x), float(y), float(z)] for z in (low, high) for x, y in inner]


def _convex_body(client: int, outline: np.ndarray, bottom: float, top: float) -> int:
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=_prism_vertices(outline, bottom, top), physicsClientId=client)
    return p.createMultiBody(0, shape, -1, [0, 0, 0], physicsClientId=client)


def container_prisms(outer: np.ndarray, opening: np.ndarray, bottom: float, floor: float,
                     rim: float) -> list[tuple[np.ndarray, float, float]]:
    """Convex prisms (outline (K, 2), bottom z, top z) that cover a container: its floor and its walls.

    The floor is the outer outline up to `floor`. Each edge of the opening gets a wall: the part
    of the outer outline beyond that edge's line, up to `rim`. A point of the outline outside the
    (convex) opening lies beyond one of its edge lines, so the walls cover everything of the
    outline outside the opening; and nothing outside the outline, which is already the conservative
    footprint: a shape past it would block room the camera saw empty (next to a robot's base, the
    sweep of its shoulder).
    """
    prisms = [(outer, bottom, max(floor, bottom + 1e-3))]
    edges = np.roll(opening, -1, axis=0) - opening
    lengths = np.linalg.norm(edges, axis=1)
    for a, edge, length in zip(opening, edges, lengths):
        if length < 1e-6:
            continue
        outward = np.array([edge[1], -edge[0]]) / length  # right of the edge is outside for CCW
        wall = clip_polygon(outer, -outward, -float(outward @ a))  # where outward . x >= outward . a
        if len(wall) >= 3 and polygon_area(wall) > 1e-7:
            prisms.append((wall, bottom, rim))
    return prisms


def prisms_body(client: int, prisms: list[tuple[np.ndarray, float, float]]) -> int:
    """One static body of convex prisms: the first its base, the others fixed links (a query without a link
    index meets them all, so the body is one obstacle as a single shape is)."""
    shapes = [p.createCollisionShape(p.GEOM_MESH, vertices=_prism_vertices(outline, low, high), physicsClientId=client)
              for outline, low, high in prisms]
    links = len(shapes) - 1
    origin, identity = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]
    return p.createMultiBody(0, shapes[0], -1, origin, linkMasses=[0.0] * links, linkCollisionShapeIndices=shapes[1:],
                             linkVisualShapeIndices=[-1] * links, linkPositions=[origin] * links,
                             linkOrientations=[identity] * links, linkInertialFramePositions=[origin] * links,
                             linkInertialFrameOrientations=[identity] * links, linkParentIndices=[0] * links,
                             linkJointTypes=[p.JOINT_FIXED] * links, linkJointAxis=[[0.0, 0.0, 1.0]] * links,
                             physicsClientId=client)


def obstacle_body(client: int, scene: PerceivedScene, obstacle: PerceivedObject) -> int:
    """One perceived object as a static collision body in `client` (see the module docstring)."""
    outline = simplify_convex(obstacle.footprint, SIMPLIFY)
    bottom = float(np.min(scene.plane.z_at(outline)))
    top = bottom + max(obstacle.height, 0.005)
    interior = obstacle.interior
    if interior is not None and len(interior.opening) >= 3 and len(interior.pixels):
        opening = simplify_convex(interior.opening, SIMPLIFY)
        floor = min(max(interior.floor_z, bottom + 0.002), top)
        return prisms_body(client, container_prisms(outline, opening, bottom, floor, top))
    return _convex_body(client, outline, bottom, top)


class PlanningScene:
    """The robot's collision world (see the module docstring); call `close` when done (or use `with`)."""

    def __init__(self, profile: RobotProfile, held: HeldShape | None = None) -> None:
        self.world = CollisionWorld()
        try:
            # a CollisionWorld is world enough; never rendered, so without the visual meshes
            self.robot = Robot(self.world, profile, visuals=False)  # type: ignore[arg-type]
            self._obstacles: list[int] = []
            if held is not None:
                self._add_held(held)
        except BaseException:
            self.world.close()
            raise

    @property
    def client(self) -> int:
        return self.world.client

    def _add_held(self, held: HeldShape) -> None:
        tcp = self.robot.world_T_tcp()[:3, 3]
        extents = body_extents(held.otype)
        body = build_body(held.otype, (float(tcp[0]), float(tcp[1]), float(tcp[2]) - 0.2), (0, 0, 0, 1), self.client)
        self.world.objects[held.name] = ObjectHandle(held.name, body, held.otype, held.otype.colors[0],
                                                     tuple(float(e) for e in extents))
        self.robot.hold(held.name)

    def hold(self, held: HeldShape | None) -> None:
        """Hang an exact copy of `held` from the tool (or nothing), as a scene made anew with it would: every earlier
        held copy, still held or let go by a place, is removed, and the fingers open first."""
        if self.robot.held is not None:
            self.robot.release()
        for name in [n for n, h in self.world.objects.items() if h.body not in self._obstacles]:
            p.removeBody(self.world.objects.pop(name).body, physicsClientId=self.client)
        self.robot.set_gripper(self.robot.profile.gripper_open)
        if held is not None:
            self._add_held(held)

    def update(self, scene: PerceivedScene, exclude: tuple[str, ...] = ()) -> PlanningSceneReport:
        """Replace the perceived obstacles with those of `scene` (objects in `exclude` are left out)."""
        started = time.perf_counter()
        for body in self._obstacles:
            p.removeBody(body, physicsClientId=self.client)
        held = self.robot.held.name if self.robot.held is not None else None
        for name in [n for n in self.world.objects if n != held]:
            handle = self.world.objects.pop(name)
            if handle.body not in self._obstacles:  # a copy let go by an earlier place: the frame sees it now
                p.removeBody(handle.body, physicsClientId=self.client)
        self._obstacles = []
        if len(scene.table_outline) >= 3:
            outline = simplify_convex(scene.table_outline, SIMPLIFY)
            top = scene.plane.z_at(outline)
            self.world.table = _convex_body(self.client, outline, float(top.min()) - TABLE_THICKNESS, float(top.max()))
            self._obstacles.append(self.world.table)
        for obstacle in scene.obstacles(exclude=exclude):
            body = obstacle_body(self.client, scene, obstacle)
            self._obstacles.append(body)
            size = obstacle.footprint.max(axis=0) - obstacle.footprint.min(axis=0)
            self.world.objects[obstacle.name] = ObjectHandle(obstacle.name, body, ObjectType(obstacle.name, "box", (
                float(size[0]), float(size[1]), float(obstacle.height))), (0.5, 0.5, 0.5, 1.0),
                (float(size[0]), float(size[1]), float(obstacle.height)))
        return PlanningSceneReport(len(self._obstacles), time.perf_counter() - started)

    def sync(self, q: np.ndarray) -> None:
        """Put the planning robot (and the held copy) at the real arm's joint angles."""
        self.robot.set_configuration(q)

    def release(self, q: np.ndarray, rests_on: float | None = None) -> None:
        """The real arm let go at `q`: the held copy stays, an obstacle from now on.

        `rests_on`: the world z of the surface the object drops onto (the place's target); the copy
        is lowered onto it, where the real object lands and where the place's way-home check put
        it (`way_home_after`). Left hanging at the release height, a centimetre or more above its
        target, it closed the way home past it that the check had found (a UR5 placing by its base).
        """
        self.sync(q)
        name = self.robot.release()
        if rests_on is not None and name is not None:
            handle = self.world.objects[name]
            (x, y, _), quaternion = p.getBasePositionAndOrientation(handle.body, physicsClientId=self.client)
            p.resetBasePositionAndOrientation(handle.body, (x, y, float(rests_on) + handle.extents[2] / 2), quaternion,
                                              physicsClientId=self.client)

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> "PlanningScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
