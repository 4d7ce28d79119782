"""Pixels <-> 3-D points with a pinhole camera and metric depth."""

from __future__ import annotations

import numpy as np

from assistant.scene.camera import Intrinsics


def pixels_to_world(u: np.ndarray, v: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics, world_T_camera: np.ndarray) -> np.ndarray:
    """Lift pixels with their depth (metres along the optical axis) to world points (..., 3)."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    z = np.asarray(depth, float)
    camera_points = np.stack([(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], axis=-1)
    return camera_points @ world_T_camera[:3, :3].T + world_T_camera[:3, 3]


def depth_image_to_world(depth: np.ndarray, intrinsics: Intrinsics, world_T_camera: np.ndarray) -> np.ndarray:
    """Every pixel of a depth image as a world point, shape (H, W, 3)."""
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    return pixels_to_world(u, v, depth, intrinsics, world_T_camera)


def world_to_pixels(points: np.ndarray, intrinsics: Intrinsics, world_T_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points (..., 3) to (u, v, depth); depth <= 0 means behind the camera."""
    points = np.asarray(points, float)
    camera_T_world = np.linalg.inv(world_T_camera)
    camera_points = points @ camera_T_world[:3, :3].T + camera_T_world[:3, 3]
    z = camera_points[..., 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = intrinsics.fx * camera_points[..., 0] / safe + intrinsics.cx
    v = intrinsics.fy * camera_points[..., 1] / safe + intrinsics.cy
    return u, v, z
