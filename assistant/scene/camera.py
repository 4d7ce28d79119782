"""The robot's camera: named viewpoints, pinhole intrinsics, and RGB / metric depth / segmentation renders.

Camera frames use the OpenCV convention (x right, y down, z along the view); `world_T_camera`
maps camera coordinates into the world. Pixel (u, v) is column u, row v, and its centre has the
coordinates (u, v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from assistant.scene.bullet import p

from assistant.scene.surfaces import Lighting

TABLE_CENTER = (0.5, 0.0)
"""Where the camera looks by default: the middle of the workspace on the table (x, y)."""


@dataclass(frozen=True)
class Viewpoint:
    """Where the camera stands, described around the point it looks at."""

    name: str
    target: tuple[float, float, float]
    distance: float
    azimuth: float
    """Degrees; 0 looks along +x (from the robot's side across the table)."""
    elevation: float
    """Degrees above the horizon; 90 is straight top-down."""
    fov: float = 58.0
    """Vertical field of view, degrees (an Asus Xtion's is about 45, its horizontal 58)."""

    def jittered(self, rng: np.random.Generator, scale: float = 1.0) -> "Viewpoint":
        """A random nearby viewpoint, for data generation."""
        tx, ty, tz = self.target
        return replace(
            self,
            target=(tx + float(rng.uniform(-0.05, 0.05)) * scale, ty + float(rng.uniform(-0.06, 0.06)) * scale, tz),
            distance=self.distance * float(1 + rng.uniform(-0.08, 0.08) * scale),
            azimuth=self.azimuth + float(rng.uniform(-10, 10)) * scale,
            elevation=float(np.clip(self.elevation + rng.uniform(-6, 6) * scale, 15, 90)),
        )

    def world_T_camera(self) -> np.ndarray:
        """4x4 camera pose; the camera's x axis stays level so "right" is defined even top-down."""
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        view = np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), -math.sin(el)])
        x_axis = np.array([math.sin(az), -math.cos(az), 0.0])
        y_axis = np.cross(view, x_axis)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = x_axis, y_axis, view
        pose[:3, 3] = np.asarray(self.target) - self.distance * view
        return pose

    def to_json(self) -> dict:
        return {"name": self.name, "target": list(self.target), "distance": self.distance,
                "azimuth": self.azimuth, "elevation": self.elevation, "fov": self.fov}

    @staticmethod
    def from_json(data: dict) -> "Viewpoint":
        return Viewpoint(name=str(data["name"]), target=tuple(float(x) for x in data["target"]),
                         distance=float(data["distance"]), azimuth=float(data["azimuth"]),
                         elevation=float(data["elevation"]), fov=float(data.get("fov", 58.0)))


def named_viewpoints(table_height: float) -> dict[str, Viewpoint]:
    """The paper's three viewpoints, from object-centric (oblique) to top-down."""
    target = (TABLE_CENTER[0], TABLE_CENTER[1], table_height)
    return {
        "oblique": Viewpoint("oblique", target, distance=0.85, azimuth=0.0, elevation=35.0),
        "high": Viewpoint("high", target, distance=0.85, azimuth=0.0, elevation=60.0),
        "top_down": Viewpoint("top_down", target, distance=0.85, azimuth=0.0, elevation=90.0),
    }


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of width x height."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_fov(width: int, height: int, vertical_fov_deg: float) -> "Intrinsics":
        """Intrinsics of PyBullet's tiny renderer for a vertical field of view.

        Its principal point is (W / 2, H / 2 - 1) in our pixel-centre convention, not the
        (W - 1) / 2, (H - 1) / 2 of an ideal pinhole: measured by fitting a tilted plane seen
        top-down at several resolutions (depth error 0.001 mm with it, up to 4 mm without).
        """
        fy = (height / 2.0) / math.tan(math.radians(vertical_fov_deg) / 2.0)
        return Intrinsics(width, height, fy, fy, width / 2.0, height / 2.0 - 1.0)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    @staticmethod
    def from_json(data: dict) -> "Intrinsics":
        return Intrinsics(int(data["width"]), int(data["height"]), float(data["fx"]), float(data["fy"]),
                          float(data["cx"]), float(data["cy"]))


@dataclass(frozen=True)
class Observation:
    """One camera frame: what every perception stage receives."""

    rgb: np.ndarray
    """uint8 (H, W, 3)."""
    depth: np.ndarray
    """float32 (H, W), metres along the optical axis; NaN where the sensor gives no depth (a rendered
    frame has none; `assistant.scene.sensing` makes them: test with `depth_sensor.valid_depth`)."""
    segmentation: np.ndarray
    """int32 (H, W): PyBullet body id per pixel, -1 for background."""
    intrinsics: Intrinsics
    world_T_camera: np.ndarray
    """The camera pose: the true one in a render, the believed one after `sensing.sense`."""
    viewpoint: Viewpoint


@dataclass(frozen=True)
class CameraSettings:
    """Resolution and clipping of the rendered images."""

    width: int = 320
    height: int = 240
    near: float = 0.05
    far: float = 4.0


def render(client: int, viewpoint: Viewpoint, settings: CameraSettings, lighting: Lighting) -> Observation:
    """Render RGB, metric depth and segmentation with the CPU tiny renderer (no display needed)."""
    world_T_camera = viewpoint.world_T_camera()
    # OpenGL camera: x right, y up, z backwards; the view matrix is camera_from_world, column-major.
    world_T_gl = world_T_camera @ np.diag([1.0, -1.0, -1.0, 1.0])
    view_matrix = np.linalg.inv(world_T_gl).T.reshape(-1).tolist()
    aspect = settings.width / settings.height
    projection = p.computeProjectionMatrixFOV(viewpoint.fov, aspect, settings.near, settings.far, physicsClientId=client)
    _, _, rgba, depth_buffer, segmentation = p.getCameraImage(
        settings.width,
        settings.height,
        viewMatrix=view_matrix,
        projectionMatrix=projection,
        renderer=p.ER_TINY_RENDERER,
        lightDirection=list(lighting.direction),
        lightColor=list(lighting.color),
        lightAmbientCoeff=lighting.ambient,
        lightDiffuseCoeff=lighting.diffuse,
        lightSpecularCoeff=lighting.specular,
        shadow=int(lighting.shadow),
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, np.uint8).reshape(settings.height, settings.width, 4)[..., :3].copy()
    buffer = np.asarray(depth_buffer, np.float32).reshape(settings.height, settings.width)
    near, far = settings.near, settings.far
    depth = (far * near / (far - (far - near) * buffer)).astype(np.float32)
    seg = np.asarray(segmentation, np.int64).reshape(settings.height, settings.width)
    seg = np.where(seg < 0, -1, seg & ((1 << 24) - 1)).astype(np.int32)
    return Observation(
        rgb=rgb,
        depth=depth,
        segmentation=seg,
        intrinsics=Intrinsics.from_fov(settings.width, settings.height, viewpoint.fov),
        world_T_camera=world_T_camera,
        viewpoint=viewpoint,
    )
