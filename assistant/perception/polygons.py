"""Convex polygons on the table plane, built fast from many points (the perceived footprints).

`assistant.scene.geometry.convex_hull_2d` is exact but pure Python; a footprint hull here is
taken over thousands of depth points per object per frame, so it goes through OpenCV. Every
polygon is (K, 2) float, counter-clockwise in world x, y (the order
`signed_distance_to_polygon` expects), without a repeated first vertex.
"""

from __future__ import annotations

import cv2
import numpy as np


def polygon_area(polygon: np.ndarray) -> float:
    """Signed area (positive for counter-clockwise)."""
    if len(polygon) < 3:
        return 0.0
    x, y = polygon[:, 0], polygon[:, 1]
    return float(0.5 * (np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]) + x[-1] * y[0] - x[0] * y[-1]))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (K, 2) of 2-D points (N, 2); fewer than 3 points come back as they are."""
    points = np.asarray(points, float).reshape(-1, 2)
    if len(points) < 3:
        return points.copy()
    # OpenCV works in float32: shift to one of the points so that millimetres keep their digits
    origin = points[0].copy()
    hull = cv2.convexHull((points - origin).astype(np.float32)).reshape(-1, 2).astype(float) + origin
    if polygon_area(hull) < 0:
        hull = hull[::-1]
    return hull


def clip_polygon(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of a convex polygon where normal . x <= offset (Sutherland-Hodgman against one line)."""
    if len(polygon) == 0:
        return polygon
    side = polygon @ normal - offset
    nxt = np.roll(np.arange(len(polygon)), -1)
    out: list[np.ndarray] = []
    for i, j in zip(range(len(polygon)), nxt):
        a, b, sa, sb = polygon[i], polygon[j], side[i], side[j]
        if sa <= 0:
            out.append(a)
        if (sa < 0 < sb) or (sb < 0 < sa):
            out.append(a + (b - a) * (sa / (sa - sb)))
    return np.array(out, float).reshape(-1, 2)


def shrink_polygon(polygon: np.ndarray, distance: float) -> np.ndarray:
    """The convex polygon moved inwards by `distance` (each edge's half-plane offset), possibly empty.

    Exact for convex polygons (the inner parallel set is the intersection of the offset
    half-planes), which the adjacent-edge intersection shortcut is not when short edges vanish.
    """
    if len(polygon) < 3 or distance <= 0:
        return polygon.copy()
    result = polygon.copy()
    edges = np.roll(polygon, -1, axis=0) - polygon
    lengths = np.linalg.norm(edges, axis=1)
    for a, edge, length in zip(polygon, edges, lengths):
        if length < 1e-9:
            continue
        outward = np.array([edge[1], -edge[0]]) / length  # right of the edge is outside for CCW
        result = clip_polygon(result, outward, float(outward @ a) - distance)
        if len(result) < 3:
            return np.zeros((0, 2))
    return result


def dilate_polygon(polygon: np.ndarray, distance: float, segments: int = 16) -> np.ndarray:
    """The convex hull of the polygon grown by a disc of `distance` (the disc as `segments` points, outside it)."""
    if distance <= 0 or len(polygon) == 0:
        return polygon.copy()
    angles = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    # the points of the circumscribed polygon: its edges touch the disc, so the hull covers it
    disc = distance / np.cos(np.pi / segments) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return convex_hull((polygon[:, None, :] + disc[None]).reshape(-1, 2))


def simplify_convex(polygon: np.ndarray, tolerance: float) -> np.ndarray:
    """Fewer vertices (Douglas-Peucker, `tolerance` metres), still convex and inside the original."""
    if len(polygon) <= 4:
        return polygon.copy()
    origin = polygon[0].copy()
    approx = cv2.approxPolyDP((polygon - origin).astype(np.float32).reshape(-1, 1, 2), tolerance, True)
    result = convex_hull(approx.reshape(-1, 2).astype(float) + origin)
    return result if len(result) >= 3 else polygon.copy()


def points_in_polygon_by(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """How far each 2-D point (N, 2) lies inside a convex CCW polygon: min over edges, negative outside.

    Inside, this is the exact distance to the boundary; outside it is a lower bound of minus the
    distance (enough to tell "inside by at least d"). Cheaper than the exact signed distance.
    """
    points = np.asarray(points, float).reshape(-1, 2)
    if len(polygon) < 3:
        return np.full(len(points), -np.inf)
    edges = np.roll(polygon, -1, axis=0) - polygon
    lengths = np.maximum(np.linalg.norm(edges, axis=1), 1e-12)
    inward = np.stack([-edges[:, 1], edges[:, 0]], axis=1) / lengths[:, None]
    return ((points[:, None, :] - polygon[None]) * inward[None]).sum(-1).min(axis=1)


def intersect_convex(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The intersection of two convex polygons (K, 2), counter-clockwise; empty (0, 2) when they do not overlap.

    `a` clipped by each edge of `b` (`clip_polygon`, float64). Two looks' footprints often share vertices and edges
    (the part of the outline that both frames saw), where OpenCV's `intersectConvexConvex` finds no overlap.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3 or len(b) < 3:
        return np.zeros((0, 2))
    if polygon_area(a) < 0:
        a = a[::-1]
    if polygon_area(b) < 0:
        b = b[::-1]
    polygon = a
    for start, end in zip(b, np.roll(b, -1, axis=0)):
        edge = end - start
        outward = np.array([edge[1], -edge[0]])  # a counter-clockwise polygon's inside is left of each edge
        polygon = clip_polygon(polygon, outward, float(outward @ start))
        if len(polygon) == 0:
            break
    if len(polygon) < 3 or polygon_area(polygon) <= 1e-12:
        return np.zeros((0, 2))
    return polygon


def convex_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between two convex polygons (K, 2), metres; 0 when they touch or overlap."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(intersect_convex(a, b)):
        return 0.0

    def to_edges(points: np.ndarray, polygon: np.ndarray) -> float:
        start, edge = polygon, np.roll(polygon, -1, axis=0) - polygon
        rel = points[:, None, :] - start[None]
        t = np.clip((rel * edge[None]).sum(-1) / np.maximum((edge * edge).sum(-1), 1e-18)[None], 0.0, 1.0)
        return float(np.linalg.norm(rel - t[..., None] * edge[None], axis=-1).min())

    return min(to_edges(a, b), to_edges(b, a))
