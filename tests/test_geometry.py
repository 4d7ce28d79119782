"""Plain geometry under the relation oracle: hulls, centroids, signed distances, polygon gaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assistant.scene.geometry import (
    ObjectGeometry,
    OrientedBox,
    convex_hull_2d,
    polygon_centroid,
    polygon_gap,
    signed_distance_to_polygon,
    yaw_rotation,
)


def square(center=(0.0, 0.0), half=0.5, yaw=0.0) -> np.ndarray:
    """Footprint of an upright box with a square base (counter-clockwise)."""
    return OrientedBox.upright((center[0], center[1], 0.0), (2 * half, 2 * half, 1.0), yaw).footprint()


def signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum() / 2.0)


def test_yaw_rotation_is_a_turn_about_z():
    """yaw_rotation(pi/2) maps +x onto +y and keeps z."""
    r = yaw_rotation(math.pi / 2)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_convex_hull_drops_interior_and_collinear_points_counter_clockwise():
    """The hull of a square's corners plus interior and edge-midpoint points is the four corners, CCW."""
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    extra = np.array([[0.5, 0.5], [0.2, 0.7], [0.5, 0.0], [1.0, 0.5], [0, 0]], float)
    hull = convex_hull_2d(np.vstack([extra, corners[::-1]]))
    assert len(hull) == 4
    assert {tuple(p) for p in hull} == {tuple(p) for p in corners}
    assert signed_area(hull) == pytest.approx(1.0)  # positive: counter-clockwise


def test_convex_hull_of_random_points_contains_them_all():
    """Every input point lies inside (or on) the hull, and the hull is CCW and convex."""
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 2))
    hull = convex_hull_2d(pts)
    assert signed_area(hull) > 0
    assert (signed_distance_to_polygon(pts, hull) <= 1e-8).all()
    # convex: every consecutive triple turns left
    a, b, c = hull, np.roll(hull, -1, 0), np.roll(hull, -2, 0)
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert (cross > 0).all()


def test_box_footprint_is_its_rotated_rectangle():
    """An upright box's footprint has four corners, its x-y area, and turns with its yaw."""
    box = OrientedBox.upright((1.0, 2.0, 0.5), (0.4, 0.2, 1.0), yaw=math.pi / 2)
    fp = box.footprint()
    assert len(fp) == 4
    assert signed_area(fp) == pytest.approx(0.08)
    np.testing.assert_allclose(fp.min(axis=0), [0.9, 1.8], atol=1e-9)  # turned 90 deg: 0.2 wide in x
    np.testing.assert_allclose(fp.max(axis=0), [1.1, 2.2], atol=1e-9)
    assert box.z_min == pytest.approx(0.0) and box.z_max == pytest.approx(1.0)


def test_polygon_centroid_is_the_area_centroid():
    """The centroid is the area centroid, not the vertex mean (an extra vertex on an edge does not move it)."""
    triangle = np.array([[0, 0], [3, 0], [0, 3]], float)
    np.testing.assert_allclose(polygon_centroid(triangle), [1.0, 1.0])
    square_with_midpoint = np.array([[0, 0], [2, 0], [2, 2], [1, 2], [0, 2]], float)
    np.testing.assert_allclose(polygon_centroid(square_with_midpoint), [1.0, 1.0])
    assert square_with_midpoint.mean(axis=0)[1] == pytest.approx(1.2)  # the vertex mean would be wrong
    box = ObjectGeometry("b", OrientedBox.upright((0.3, -0.2, 0.1), (0.1, 0.3, 0.2), yaw=0.7))
    np.testing.assert_allclose(box.footprint_center(), [0.3, -0.2], atol=1e-9)


def test_signed_distance_is_negative_inside_and_exact_outside():
    """Signed distance to a unit square: -depth inside, 0 on the edge, Euclidean outside (also at corners)."""
    sq = square(half=0.5)
    pts = np.array([[0, 0], [0.4, 0], [0.5, 0.2], [1.5, 0], [0, -2.0], [1.5, 1.5]], float)
    d = signed_distance_to_polygon(pts, sq)
    np.testing.assert_allclose(d, [-0.5, -0.1, 0.0, 1.0, 1.5, math.sqrt(2)], atol=1e-12)


def test_signed_distance_keeps_the_batch_shape():
    """Points of shape (H, W, 2) give distances of shape (H, W) (the per-pixel use)."""
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 7), np.linspace(-1, 1, 5)), axis=-1)
    d = signed_distance_to_polygon(grid, square())
    assert d.shape == (5, 7)
    assert d[2, 3] == pytest.approx(-0.5)


def test_signed_distance_of_a_rotated_square():
    """A square turned by 45 degrees: its vertex on +x lies at half*sqrt(2); distance from further out is exact."""
    diamond = square(half=0.5, yaw=math.pi / 4)
    tip = 0.5 * math.sqrt(2)
    d = signed_distance_to_polygon(np.array([[tip, 0], [tip + 0.3, 0], [0, 0]]), diamond)
    np.testing.assert_allclose(d, [0.0, 0.3, -0.5], atol=1e-9)


def test_polygon_gap_is_zero_when_overlapping_or_touching():
    """Overlapping, nested, touching and crossing (no vertex inside) polygons all have gap 0."""
    a = square(half=0.5)
    assert polygon_gap(a, square((0.5, 0.5), 0.5)) == 0.0  # overlap
    assert polygon_gap(a, square((0.0, 0.0), 0.1)) == 0.0  # nested
    assert polygon_gap(a, square((1.0, 0.0), 0.5)) == 0.0  # touching edges
    # a long thin bar crossing the square with no vertex inside either polygon
    bar = OrientedBox.upright((0, 0, 0), (3.0, 0.2, 1.0)).footprint()
    assert polygon_gap(a, bar) == 0.0
    assert polygon_gap(bar, a) == 0.0


@pytest.mark.parametrize("dx, dy, expected", [
    (2.0, 0.0, 1.0),          # side by side along x
    (0.0, -1.25, 0.25),       # along y
    (2.0, 2.0, math.sqrt(2)),  # corner to corner
    (1.5, 0.2, 0.5),          # offset, edge to edge
])
def test_polygon_gap_of_separated_squares_is_exact(dx, dy, expected):
    """The gap between two separated unit squares is the exact Euclidean distance, symmetric in its arguments."""
    a, b = square(half=0.5), square((dx, dy), 0.5)
    assert polygon_gap(a, b) == pytest.approx(expected, abs=1e-9)
    assert polygon_gap(b, a) == pytest.approx(expected, abs=1e-9)


def test_polygon_gap_with_rotated_boxes():
    """A square turned 45 degrees points its vertex at the other: gap = centre distance - 0.5 - 0.5*sqrt(2)."""
    a = square(half=0.5)
    diamond = square((2.0, 0.0), 0.5, yaw=math.pi / 4)
    assert polygon_gap(a, diamond) == pytest.approx(2.0 - 0.5 - 0.5 * math.sqrt(2), abs=1e-9)
    two_diamonds = polygon_gap(square(half=0.5, yaw=math.pi / 4), diamond)
    assert two_diamonds == pytest.approx(2.0 - math.sqrt(2), abs=1e-9)
    # rotation of both boxes about the same centre keeps the gap (rigid motion)
    for yaw in (0.3, 1.1, 2.5):
        rot = yaw_rotation(yaw)[:2, :2]
        assert polygon_gap(a @ rot.T, diamond @ rot.T) == pytest.approx(2.0 - 0.5 - 0.5 * math.sqrt(2), abs=1e-9)
