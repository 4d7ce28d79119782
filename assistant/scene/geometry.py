"""Plain geometric descriptions of objects, independent of the physics engine.

The relation oracle works on these, so it can be tested with constructed poses and evaluated
densely (thousands of hypothetical placements) without touching PyBullet. Frames follow the
`world_T_x` rule: a pose maps coordinates in frame x into the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def yaw_rotation(yaw: float) -> np.ndarray:
    """Rotation matrix of a turn by `yaw` radians about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class OrientedBox:
    """A box in the world: centre (3,), rotation world_R_box (3, 3), half extents (3,)."""

    center: np.ndarray
    rotation: np.ndarray
    half_extents: np.ndarray

    @staticmethod
    def upright(center: tuple[float, float, float], size: tuple[float, float, float], yaw: float = 0.0) -> "OrientedBox":
        """A box standing upright, turned by `yaw`, with full extents `size`."""
        return OrientedBox(np.asarray(center, float), yaw_rotation(yaw), np.asarray(size, float) / 2.0)

    def corners(self) -> np.ndarray:
        """The eight corners in world coordinates, shape (8, 3)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return self.center + (signs * self.half_extents) @ self.rotation.T

    @property
    def z_min(self) -> float:
        return float(self.corners()[:, 2].min())

    @property
    def z_max(self) -> float:
        return float(self.corners()[:, 2].max())

    def footprint(self) -> np.ndarray:
        """Convex outline of the box seen from above, counter-clockwise (N, 2)."""
        return convex_hull_2d(self.corners()[:, :2])


@dataclass(frozen=True)
class ObjectGeometry:
    """What the oracle needs to know about one object: its box and, for containers, its interior."""

    name: str
    box: OrientedBox
    interior: OrientedBox | None = None
    support: bool = False
    container: bool = False

    @property
    def z_min(self) -> float:
        return self.box.z_min

    @property
    def z_max(self) -> float:
        return self.box.z_max

    def footprint(self) -> np.ndarray:
        return self.box.footprint()

    def footprint_center(self) -> np.ndarray:
        return polygon_centroid(self.footprint())


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the convex hull of 2-D points, counter-clockwise, no repeats."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in points})
    if len(pts) <= 2:
        return np.array(pts, float)

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], float)


def polygon_centroid(polygon: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon (N, 2)."""
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return polygon.mean(axis=0)
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    return np.array([cx, cy])


def signed_distance_to_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Signed distance of 2-D points (..., 2) to a convex CCW polygon: negative inside.

    Vectorised, because the ground-truth maps evaluate it at every pixel of an image.
    """
    pts = np.asarray(points, float)
    flat = pts.reshape(-1, 2)
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    edge = b - a  # (E, 2)
    rel = flat[:, None, :] - a[None, :, :]  # (P, E, 2)
    t = np.clip((rel * edge).sum(-1) / np.maximum((edge * edge).sum(-1), 1e-18), 0.0, 1.0)
    closest = a[None] + t[..., None] * edge[None]
    dist = np.linalg.norm(flat[:, None, :] - closest, axis=-1).min(axis=1)
    # inside a CCW convex polygon: every edge has the point on its left
    side = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    inside = (side >= 0).all(axis=1)
    return np.where(inside, -dist, dist).reshape(pts.shape[:-1])


def polygon_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest distance between two convex polygons; 0 when they touch or overlap."""
    if (signed_distance_to_polygon(p, q) <= 0).any() or (signed_distance_to_polygon(q, p) <= 0).any():
        return 0.0
    if _edges_cross(p, q):
        return 0.0
    return float(min(signed_distance_to_polygon(p, q).min(), signed_distance_to_polygon(q, p).min()))


def _edges_cross(p: np.ndarray, q: np.ndarray) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        for j in range(len(q)):
            c, d = q[j], q[(j + 1) % len(q)]
            if orient(a, b, c) * orient(a, b, d) < 0 and orient(c, d, a) * orient(c, d, b) < 0:
                return True
    return False
