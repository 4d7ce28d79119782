"""The simulated tabletop: one object that owns one PyBullet client.

Nothing else in the package connects to PyBullet; code that needs the simulation receives a
`World` (or its `client` id) and passes the id on every call, so several worlds can live in one
process (tests, worker pools) without sharing state.

World layout (metres): z up; the table top is the plane z = TABLE_HEIGHT; the scene camera looks
across the table along +x from behind its near edge (x < 0); the arm stands at the far edge
(x ~ 0.95, facing the camera: at the near edge its base would hide the workspace from the camera,
see robots/panda.toml); objects stand in `WORKSPACE`.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from assistant.scene.bullet import p

from assistant.errors import DisplayUnavailableError, SimulationError
from assistant.scene.assets import body_extents, build_body
from assistant.scene.camera import CameraSettings, Observation, Viewpoint, render
from assistant.scene.catalog import RGBA, ObjectType, get_object_type
from assistant.scene.geometry import ObjectGeometry, OrientedBox, signed_distance_to_polygon
from assistant.scene.surfaces import TABLECLOTHS, Lighting, Tablecloth

TABLE_HEIGHT = 0.625
TABLE_TOP_CENTER = (0.45, 0.0)
TABLE_TOP_SIZE = (1.1, 1.5)
WORKSPACE = ((0.30, 0.70), (-0.28, 0.28))
"""x and y ranges where scenes put objects: on the table, in view of every named viewpoint."""
ROBOT_ZONE = ((0.10, 0.86), (0.15, 0.83), (0.25, 0.75), (0.35, 0.68), (math.inf, 0.63))
"""The robot's strip at the far edge of the table top, as (object height up to, first x the robot
holds): every profile's base stands at x >= 0.87 on the top, and the UR5's folded elbow at home
comes down to x 0.76 at 25 cm above it and 0.64 at 45 cm. An object reaching into the strip is
knocked over when the arm is set up or moves, so the scenes a robot works in keep every
footprint in front of it (`assistant.scene.scene_file.check_robot_clearance`)."""
TABLE_EDGE_MARGIN = 0.01
"""How far (metres) a scene object's footprint keeps inside the table top's edges."""
DEFAULT_FLOOR = (0.55, 0.52, 0.48, 1.0)


def robot_zone_x(height: float) -> float:
    """The first x of the robot's strip (`ROBOT_ZONE`) for an object `height` metres tall."""
    return next(x for top, x in ROBOT_ZONE if height <= top)


DISPLAY_TIMEOUT = 5.0
"""Seconds the display probe may take (a display on an unreachable host would otherwise hang the run)."""
_OPEN_DISPLAY = ("import ctypes, ctypes.util, sys\n"
                 "name = ctypes.util.find_library('X11')\n"
                 "if name is None: sys.exit(3)\n"
                 "x11 = ctypes.cdll.LoadLibrary(name)\n"
                 "x11.XOpenDisplay.restype = ctypes.c_void_p\n"
                 "x11.XOpenDisplay.argtypes = [ctypes.c_char_p]\n"
                 "sys.exit(0 if x11.XOpenDisplay(None) else 1)\n")


def check_display() -> None:
    """Make sure an X display answers before PyBullet opens its window; a DisplayUnavailableError (exit 6) if not.

    PyBullet's GUI waits forever for a display that is named but not there (DISPLAY=:99 with no
    server), so the display is opened first in a child process, which is given `DISPLAY_TIMEOUT`.
    """
    display = os.environ.get("DISPLAY")
    advice = "run without --gui (the images in --out show the result), or under xvfb-run"
    if not display:
        raise DisplayUnavailableError(f"--gui needs a display, and DISPLAY is not set; {advice}")
    try:
        probe = subprocess.run([sys.executable, "-c", _OPEN_DISPLAY], timeout=DISPLAY_TIMEOUT, capture_output=True)
    except subprocess.TimeoutExpired:
        raise DisplayUnavailableError(f"--gui: the display {display!r} did not answer within {DISPLAY_TIMEOUT:g} s; "
                                      f"{advice}") from None
    if probe.returncode == 3:
        raise DisplayUnavailableError(f"--gui needs the X11 library (libX11), which is not installed; {advice}")
    if probe.returncode != 0:
        raise DisplayUnavailableError(f"--gui: no X server answers on DISPLAY={display!r}; start one, fix DISPLAY, "
                                      f"or {advice}")


@dataclass(frozen=True)
class ObjectHandle:
    """A spawned object: its id in the scene, catalog type, body id and instance colour."""

    name: str
    """The object's id in the scene: its type's name, or the instance id when a type appears more than once."""
    body: int
    otype: ObjectType
    color: RGBA
    extents: tuple[float, float, float]


@dataclass(frozen=True)
class SettleReport:
    settled: bool
    seconds: float


class World:
    """A PyBullet world in DIRECT mode with a table, a floor and the objects put on it."""

    def __init__(
        self,
        *,
        tablecloth: Tablecloth | None = None,
        lighting: Lighting | None = None,
        camera: CameraSettings | None = None,
        floor_color: RGBA = DEFAULT_FLOOR,
        timestep: float = 1.0 / 240.0,
        gui: bool = False,
    ) -> None:
        """`gui=True` opens PyBullet's window (needs a display) and runs physics in real time."""
        if gui:
            check_display()
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise SimulationError("could not start a PyBullet physics server" + (" with a window" if gui else ""))
        self.realtime = gui
        self.timestep = timestep
        self.lighting = lighting or Lighting()
        self.camera = camera or CameraSettings()
        self.objects: dict[str, ObjectHandle] = {}
        self._textures = tempfile.TemporaryDirectory(prefix="assistant-textures-")
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setTimeStep(timestep, physicsClientId=self.client)
        self.floor = self._build_floor(floor_color)
        self.table, self.table_top = self._build_table()
        self.tablecloth = tablecloth or TABLECLOTHS["white"]
        self.set_tablecloth(self.tablecloth)

    # -- lifetime ------------------------------------------------------------------------
    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(physicsClientId=self.client)
            self.client = -1
            self._textures.cleanup()

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- static furniture ----------------------------------------------------------------
    def _build_floor(self, color: RGBA) -> int:
        collision = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        visual = p.createVisualShape(p.GEOM_BOX, halfExtents=[6, 6, 0.001], rgbaColor=list(color),
                                     physicsClientId=self.client)
        return p.createMultiBody(0, collision, visual, [0, 0, 0], physicsClientId=self.client)

    def _build_table(self) -> tuple[int, int]:
        sx, sy = TABLE_TOP_SIZE
        thickness = 0.04
        cx, cy = TABLE_TOP_CENTER
        top_half = [sx / 2, sy / 2, thickness / 2]
        top_collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=top_half, physicsClientId=self.client)
        top_visual = p.createVisualShape(p.GEOM_BOX, halfExtents=top_half, physicsClientId=self.client)
        top = p.createMultiBody(0, top_collision, top_visual, [cx, cy, TABLE_HEIGHT - thickness / 2],
                                physicsClientId=self.client)
        leg_height = TABLE_HEIGHT - thickness
        leg_half = [0.03, 0.03, leg_height / 2]
        leg_visual = p.createVisualShape(p.GEOM_BOX, halfExtents=leg_half, rgbaColor=[0.3, 0.25, 0.2, 1],
                                         physicsClientId=self.client)
        for dx in (-1, 1):
            for dy in (-1, 1):
                p.createMultiBody(0, -1, leg_visual, [cx + dx * (sx / 2 - 0.06), cy + dy * (sy / 2 - 0.06), leg_height / 2],
                                  physicsClientId=self.client)
        return top, top

    def set_tablecloth(self, tablecloth: Tablecloth, rng: np.random.Generator | None = None) -> None:
        """Texture the table top with a tablecloth (the texture file lives as long as the world)."""
        path = Path(self._textures.name) / f"{tablecloth.name.replace(' ', '_')}_{len(list(Path(self._textures.name).iterdir()))}.png"
        cv2.imwrite(str(path), cv2.cvtColor(tablecloth.texture(rng), cv2.COLOR_RGB2BGR))
        texture = p.loadTexture(str(path), physicsClientId=self.client)
        p.changeVisualShape(self.table_top, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1],
                            physicsClientId=self.client)
        self.tablecloth = tablecloth

    # -- objects -------------------------------------------------------------------------
    def add_object(
        self,
        name: str,
        position: tuple[float, float],
        yaw: float = 0.0,
        *,
        color: RGBA | None = None,
        bottom_z: float | None = None,
        drop: float = 0.004,
        scale: tuple[float, float, float] | None = None,
        object_id: str | None = None,
    ) -> ObjectHandle:
        """Put a catalog object at (x, y), turned by `yaw`, resting on whatever is below it.

        `bottom_z` overrides the height of the object's bottom; by default it is the top of the
        surface under (x, y) (table, an object's top, or a container's floor) plus `drop`.
        `scale` multiplies the catalog size per axis (`ObjectType.scaled`); the handle's `otype`
        is then the scaled type, so geometry, the oracle and rendering all see the instance's size.
        `object_id` is the key of this instance in `objects` (several of one type: "mug_1", "mug_2");
        by default the type's name. The handle's `name` is that key, `otype.name` the type.
        """
        key = object_id or name
        if key in self.objects:
            raise SimulationError(f"the scene already holds an object {key!r}; give this {name} another id")
        otype = get_object_type(name)
        if scale is not None:
            otype = otype.scaled(tuple(float(f) for f in scale))
        extents = body_extents(otype)
        if bottom_z is None:
            bottom_z = self.surface_height(position)
        center = (float(position[0]), float(position[1]), float(bottom_z + drop + extents[2] / 2))
        orientation = p.getQuaternionFromEuler((0.0, 0.0, float(yaw)))
        body = build_body(otype, center, orientation, self.client)
        rgba = tuple(color) if color is not None else otype.colors[0]
        p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=self.client)
        handle = ObjectHandle(key, body, otype, rgba, tuple(float(e) for e in extents))
        self.objects[key] = handle
        return handle

    def remove_object(self, name: str) -> None:
        handle = self.objects.pop(name)
        p.removeBody(handle.body, physicsClientId=self.client)

    def name_of_body(self, body: int) -> str | None:
        for handle in self.objects.values():
            if handle.body == body:
                return handle.name
        return None

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation matrix world_R_object (3, 3) of an object."""
        position, quaternion = p.getBasePositionAndOrientation(self.objects[name].body, physicsClientId=self.client)
        rotation = np.array(p.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
        return np.array(position), rotation

    def yaw(self, name: str) -> float:
        _, rotation = self.pose(name)
        return math.atan2(rotation[1, 0], rotation[0, 0])

    def geometry(self, name: str) -> ObjectGeometry:
        """The object's current box (and interior), as the oracle sees it."""
        handle = self.objects[name]
        position, rotation = self.pose(name)
        extents = np.asarray(handle.extents)
        box = OrientedBox(position, rotation, extents / 2)
        interior = None
        if handle.otype.container:
            ix, iy, depth = handle.otype.interior_size
            half = np.array([ix / 2, iy / 2, depth / 2])
            offset = rotation @ np.array([0.0, 0.0, -extents[2] / 2 + handle.otype.wall + depth / 2])
            interior = OrientedBox(position + offset, rotation, half)
        return ObjectGeometry(name, box, interior, support=handle.otype.support, container=handle.otype.container)

    def geometries(self) -> dict[str, ObjectGeometry]:
        return {name: self.geometry(name) for name in self.objects}

    def surface_height(self, position: tuple[float, float], exclude: str | None = None) -> float:
        """Height of the highest surface under (x, y): the table, an object's top or a container's floor."""
        point = np.asarray(position, float)[None, :]
        height = TABLE_HEIGHT
        for name in self.objects:
            if name == exclude:
                continue
            geometry = self.geometry(name)
            if signed_distance_to_polygon(point, geometry.footprint())[0] > 0:
                continue
            if geometry.interior is not None and signed_distance_to_polygon(point, geometry.interior.footprint())[0] <= 0:
                height = max(height, geometry.interior.z_min)
            else:
                height = max(height, geometry.z_max)
        return height

    def overlapping(self, name: str, margin: float = 0.0) -> list[str]:
        """Other objects whose collision shapes come within `margin` of this one."""
        body = self.objects[name].body
        hits = []
        for other, handle in self.objects.items():
            if other == name:
                continue
            if p.getClosestPoints(body, handle.body, distance=margin, physicsClientId=self.client):
                hits.append(other)
        return hits

    # -- physics and rendering -------------------------------------------------------------
    def step(self, steps: int = 1) -> None:
        for _ in range(steps):
            p.stepSimulation(physicsClientId=self.client)
            if self.realtime:  # a person is watching the window
                time.sleep(self.timestep)

    def settle(self, max_seconds: float = 2.0, speed_tolerance: float = 0.01) -> SettleReport:
        """Run physics until every object is at rest (or time runs out)."""
        steps_per_check = 12
        elapsed = 0.0
        calm_checks = 0
        while elapsed < max_seconds:
            self.step(steps_per_check)
            elapsed += steps_per_check * self.timestep
            fastest = 0.0
            for handle in self.objects.values():
                linear, angular = p.getBaseVelocity(handle.body, physicsClientId=self.client)
                fastest = max(fastest, float(np.linalg.norm(linear)), float(np.linalg.norm(angular)) * 0.05)
            calm_checks = calm_checks + 1 if fastest < speed_tolerance else 0
            if calm_checks >= 3:
                return SettleReport(True, elapsed)
        return SettleReport(False, elapsed)

    def render(self, viewpoint: Viewpoint) -> Observation:
        return render(self.client, viewpoint, self.camera, self.lighting)
