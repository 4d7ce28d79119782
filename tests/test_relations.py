"""The relation oracle: each geometric definition of assistant.scene.relations, pinned on constructed poses.

World convention (all named viewpoints look along +x from the robot's side of the table): +x is
"behind", -x "in front", -y "right", +y "left" as seen through the camera.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from assistant.relation import DIRECTIONAL, Relation
from assistant.scene.camera import Viewpoint, named_viewpoints
from assistant.scene.geometry import ObjectGeometry, OrientedBox, polygon_gap, signed_distance_to_polygon
from assistant.scene.relations import (
    OracleConfig,
    ViewerFrame,
    angle_in_viewer_frame,
    judge,
    placement_scores,
)
from assistant.scene.world import TABLE_HEIGHT

Z0 = TABLE_HEIGHT
REF_XY = (0.5, 0.0)
CONFIG = OracleConfig()

WORLD_DIRECTION = {
    Relation.RIGHT: (0.0, -1.0),
    Relation.BEHIND: (1.0, 0.0),
    Relation.LEFT: (0.0, 1.0),
    Relation.IN_FRONT: (-1.0, 0.0),
}
"""Unit table-plane directions of each relation for a viewer looking along +x."""

AXIS_DEGREES = {Relation.RIGHT: 0.0, Relation.BEHIND: 90.0, Relation.LEFT: 180.0, Relation.IN_FRONT: -90.0}


def _viewers() -> dict[str, ViewerFrame]:
    views = {"facing+x": ViewerFrame.facing((1, 0))}
    for name, viewpoint in named_viewpoints(TABLE_HEIGHT).items():
        views[name] = ViewerFrame.from_camera_pose(viewpoint.world_T_camera())
    return views


VIEWERS = _viewers()
FACING_X = VIEWERS["facing+x"]


def on_table(name: str, xy, size, *, yaw: float = 0.0, bottom: float = Z0, support: bool = False) -> ObjectGeometry:
    """A solid upright box standing with its bottom at `bottom`."""
    box = OrientedBox.upright((xy[0], xy[1], bottom + size[2] / 2), size, yaw)
    return ObjectGeometry(name, box, support=support)


def container(name: str, xy, size, *, wall: float = 0.008, yaw: float = 0.0, bottom: float = Z0) -> ObjectGeometry:
    """An open box with walls and a floor of thickness `wall`; its interior sits on the floor."""
    sx, sy, sz = size
    box = OrientedBox.upright((xy[0], xy[1], bottom + sz / 2), size, yaw)
    depth = sz - wall
    interior = OrientedBox.upright((xy[0], xy[1], bottom + wall + depth / 2), (sx - 2 * wall, sy - 2 * wall, depth), yaw)
    return ObjectGeometry(name, box, interior, container=True)


def cube(xy, *, bottom: float = Z0, side: float = 0.05, name: str = "cube", yaw: float = 0.0) -> ObjectGeometry:
    return on_table(name, xy, (side, side, side), bottom=bottom, yaw=yaw)


def offset_at(angle_deg: float, distance: float, viewer: ViewerFrame, origin=REF_XY) -> tuple[float, float]:
    """The table point at `distance` from `origin` in the viewer-frame direction `angle_deg` (right = 0, behind = 90)."""
    a = math.radians(angle_deg)
    d = distance * (math.cos(a) * viewer.right + math.sin(a) * viewer.forward)
    return (origin[0] + float(d[0]), origin[1] + float(d[1]))


BOWL = container("bowl", REF_XY, (0.17, 0.17, 0.07))
BOOK = on_table("book", REF_XY, (0.22, 0.16, 0.03), support=True)
BOX = on_table("box", REF_XY, (0.18, 0.14, 0.10), support=True)


def canonical_pair(relation: Relation) -> tuple[ObjectGeometry, ObjectGeometry]:
    """A clear-cut (subject, reference) example of `relation` for a viewer looking along +x."""
    if relation is Relation.INSIDE:
        return cube(REF_XY, bottom=BOWL.interior.z_min, side=0.04), BOWL
    if relation is Relation.ON_TOP:
        return cube(REF_XY, bottom=BOOK.z_max), BOOK
    dx, dy = WORLD_DIRECTION[relation]
    return cube((REF_XY[0] + 0.2 * dx, REF_XY[1] + 0.2 * dy)), BOX


# --- the viewer frame -------------------------------------------------------------------


@pytest.mark.parametrize("name", list(VIEWERS))
def test_every_named_viewpoint_sees_plus_x_behind_and_minus_y_right(name):
    """All named viewpoints (incl. top_down) and facing((1, 0)) agree: forward (behind) = +x, right = -y."""
    viewer = VIEWERS[name]
    np.testing.assert_allclose(viewer.forward, [1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(viewer.right, [0.0, -1.0], atol=1e-9)


@pytest.mark.parametrize("azimuth", [0.0, 37.0, 90.0, 180.0, -120.0])
@pytest.mark.parametrize("elevation", [15.0, 35.0, 60.0, 89.0, 90.0])
def test_camera_viewer_frame_follows_the_azimuth(azimuth, elevation):
    """From oblique to straight down, a camera at azimuth a has forward = (cos a, sin a) and right = forward x z."""
    pose = Viewpoint("v", (0.5, 0.0, Z0), 0.85, azimuth, elevation).world_T_camera()
    viewer = ViewerFrame.from_camera_pose(pose)
    a = math.radians(azimuth)
    np.testing.assert_allclose(viewer.forward, [math.cos(a), math.sin(a)], atol=1e-9)
    right3 = np.cross([*viewer.forward, 0.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(viewer.right, right3[:2], atol=1e-12)


def test_camera_right_is_image_right():
    """The viewer's right is where the image's u axis (camera x) points on the table."""
    pose = named_viewpoints(TABLE_HEIGHT)["oblique"].world_T_camera()
    viewer = ViewerFrame.from_camera_pose(pose)
    camera_x = pose[:3, 0][:2]
    assert float(camera_x @ viewer.right) == pytest.approx(1.0)


def test_angle_in_viewer_frame_axes():
    """angle_in_viewer_frame: right = 0, behind = 90, left = 180, in front = -90 degrees."""
    for relation, direction in WORLD_DIRECTION.items():
        angle = angle_in_viewer_frame(np.asarray(direction), FACING_X)
        assert (angle - AXIS_DEGREES[relation] + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-9)


# --- each relation, alone ---------------------------------------------------------------


@pytest.mark.parametrize("viewer_name", list(VIEWERS))
@pytest.mark.parametrize("relation", list(Relation))
def test_each_relation_holds_alone(relation, viewer_name):
    """A clear-cut example of each relation makes that relation, and only it, hold (for every viewer looking along +x)."""
    subject, reference = canonical_pair(relation)
    verdict = judge(subject, reference, VIEWERS[viewer_name])
    assert verdict.holding == (relation,)
    assert verdict.scores[relation] > 0.75
    assert all(0.0 <= s <= 1.0 for s in verdict.scores.values())
    assert all(s <= 0.5 for r, s in verdict.scores.items() if r is not relation)


@pytest.mark.parametrize("relation", DIRECTIONAL)
def test_rotated_viewer_flips_the_labels(relation):
    """A viewer facing +y: right = +x, behind = +y, left = -x, in front = -y (facing() and a camera at azimuth 90 agree)."""
    expected = {Relation.RIGHT: (1, 0), Relation.BEHIND: (0, 1), Relation.LEFT: (-1, 0), Relation.IN_FRONT: (0, -1)}
    dx, dy = expected[relation]
    subject = cube((REF_XY[0] + 0.2 * dx, REF_XY[1] + 0.2 * dy))
    camera = ViewerFrame.from_camera_pose(Viewpoint("side", (0.5, 0.0, Z0), 0.85, 90.0, 40.0).world_T_camera())
    for viewer in (ViewerFrame.facing((0, 1)), camera):
        assert judge(subject, BOX, viewer).holding == (relation,)
    # and the same subject, seen from the robot's side, forms the relation a quarter turn on
    seen_from_x = {v: k for k, v in WORLD_DIRECTION.items()}[(float(dx), float(dy))]
    assert judge(subject, BOX, FACING_X).holding == (seen_from_x,)


def test_opposite_viewer_swaps_every_direction():
    """A viewer facing -x sees left as right and behind as in front."""
    swap = {Relation.LEFT: Relation.RIGHT, Relation.RIGHT: Relation.LEFT,
            Relation.BEHIND: Relation.IN_FRONT, Relation.IN_FRONT: Relation.BEHIND}
    opposite = ViewerFrame.facing((-1, 0))
    for relation in DIRECTIONAL:
        subject, reference = canonical_pair(relation)
        assert judge(subject, reference, opposite).holding == (swap[relation],)


# --- boundaries between neighbouring directions -----------------------------------------


NEIGHBOURS = [
    (Relation.RIGHT, Relation.BEHIND),
    (Relation.BEHIND, Relation.LEFT),
    (Relation.LEFT, Relation.IN_FRONT),
    (Relation.IN_FRONT, Relation.RIGHT),
]


@pytest.mark.parametrize("first, second", NEIGHBOURS)
@pytest.mark.parametrize("viewer_name", ["facing+x", "oblique"])
def test_forty_degrees_off_an_axis_keeps_its_relation(first, second, viewer_name):
    """40 degrees off `first`'s axis towards `second` -> first holds; 50 -> second holds; never both."""
    viewer = VIEWERS[viewer_name]
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    towards = 1.0 if (AXIS_DEGREES[second] - AXIS_DEGREES[first]) % 360 == 90 else -1.0
    for off, expected in ((40.0, first), (50.0, second), (5.0, first), (85.0, second)):
        subject = cube(offset_at(AXIS_DEGREES[first] + towards * off, 0.2, viewer), side=0.1)
        assert judge(subject, reference, viewer).holding == (expected,), off


@pytest.mark.parametrize("first, second", NEIGHBOURS)
def test_exactly_at_forty_five_degrees_neither_holds_and_scores_meet_at_one_half(first, second):
    """On the 45-degree boundary neither neighbour holds and both scores are exactly 0.5 (continuity)."""
    reference = on_table("r", (0.5, 0.0), (0.125, 0.125, 0.125))
    # exactly representable offsets on the diagonal between the two world directions
    d1, d2 = np.asarray(WORLD_DIRECTION[first]), np.asarray(WORLD_DIRECTION[second])
    dx, dy = 0.25 * (d1 + d2)
    subject = on_table("s", (0.5 + dx, dy), (0.125, 0.125, 0.125))
    verdict = judge(subject, reference, FACING_X)
    assert verdict.holding == ()
    assert verdict.scores[first] == pytest.approx(0.5, abs=1e-12)
    assert verdict.scores[second] == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("first, second", NEIGHBOURS)
def test_scores_are_continuous_across_the_sector_boundary(first, second):
    """Scores just either side of a 45-degree boundary differ from 0.5 by at most the tiny angle step."""
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    towards = 1.0 if (AXIS_DEGREES[second] - AXIS_DEGREES[first]) % 360 == 90 else -1.0
    for off in (44.99, 45.01):
        subject = cube(offset_at(AXIS_DEGREES[first] + towards * off, 0.2, FACING_X), side=0.1)
        scores = judge(subject, reference, FACING_X).scores
        assert abs(scores[first] - 0.5) < 1e-3 and abs(scores[second] - 0.5) < 1e-3
        assert (scores[first] > 0.5) == (off < 45.0)
        assert (scores[second] > 0.5) == (off > 45.0)


def test_direction_score_falls_with_the_angle_off_axis():
    """The left score is highest on the axis and falls monotonically to 0.5 at 45 degrees and to 0 at 90."""
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    offs = np.linspace(0.0, 89.0, 30)
    scores = [judge(cube(offset_at(180.0 + o, 0.2, FACING_X), side=0.1), reference, FACING_X).scores[Relation.LEFT]
              for o in offs]
    assert scores[0] == pytest.approx(1.0)
    assert all(a > b for a, b in zip(scores, scores[1:]))
    far_off = judge(cube(offset_at(270.0, 0.2, FACING_X), side=0.1), reference, FACING_X)
    assert far_off.scores[Relation.LEFT] == pytest.approx(0.0, abs=1e-9)


# --- distance -----------------------------------------------------------------------------


def test_gap_beyond_far_gap_forms_no_direction():
    """Left holds up to far_gap between footprints, not beyond; a larger far_gap lets it hold again."""
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    half = 0.05 + 0.025  # both half widths along y

    def left_at_gap(gap: float, config: OracleConfig = CONFIG):
        return judge(cube((REF_XY[0], REF_XY[1] + half + gap)), reference, FACING_X, config)

    assert left_at_gap(CONFIG.far_gap - 0.01).holding == (Relation.LEFT,)
    beyond = left_at_gap(CONFIG.far_gap + 0.01)
    assert beyond.holding == ()
    assert beyond.scores[Relation.LEFT] <= 0.5
    assert left_at_gap(2 * CONFIG.far_gap + 0.01).scores[Relation.LEFT] == 0.0
    assert left_at_gap(CONFIG.far_gap + 0.01, OracleConfig(far_gap=0.5)).holding == (Relation.LEFT,)


def test_proximity_is_full_up_to_near_gap_then_falls():
    """On the left axis the score is 1 for gaps up to near_gap and falls linearly to 0.5 at far_gap."""
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    half = 0.075
    gaps = [0.0, 0.05, CONFIG.near_gap, 0.2, 0.3, CONFIG.far_gap - 1e-6]
    scores = [judge(cube((REF_XY[0], REF_XY[1] + half + g)), reference, FACING_X).scores[Relation.LEFT] for g in gaps]
    np.testing.assert_allclose(scores[:3], 1.0, atol=1e-9)
    for g, s in zip(gaps[3:], scores[3:]):
        proximity = 1 - (g - CONFIG.near_gap) / (CONFIG.far_gap - CONFIG.near_gap)
        assert s == pytest.approx(0.5 + 0.5 * proximity, abs=1e-6)


@pytest.mark.parametrize("subject_height, reference_height", [(0.05, 0.015), (0.012, 0.10), (0.012, 0.012)])
def test_thin_objects_side_by_side_on_the_table_have_directions(subject_height, reference_height):
    """A plate- or domino-thin object standing on the table beside another forms a direction (not "stacked")."""
    reference = on_table("thin", REF_XY, (0.22, 0.22, reference_height))
    subject = on_table("s", (REF_XY[0], REF_XY[1] + 0.2), (0.05, 0.05, subject_height))
    assert judge(subject, reference, FACING_X).holding == (Relation.LEFT,)
    assert judge(reference, subject, FACING_X).holding == (Relation.RIGHT,)
    # ... while an object resting on the thin one (a millimetre sunk in) still forms no direction
    resting = on_table("s", (REF_XY[0], REF_XY[1] + 0.12), (0.05, 0.05, subject_height), bottom=reference.z_max - 0.001)
    assert judge(resting, reference, FACING_X).holding == ()


def test_overlapping_footprints_still_have_a_direction_when_the_centre_is_outside():
    """Touching or overlapping footprints (gap 0) keep a direction as long as S's centre is outside R's footprint."""
    reference = on_table("r", REF_XY, (0.1, 0.1, 0.1))
    subject = on_table("s", (REF_XY[0], REF_XY[1] + 0.07), (0.1, 0.1, 0.05))  # overlaps by 3 cm
    assert judge(subject, reference, FACING_X).holding == (Relation.LEFT,)
    inside_footprint = on_table("s", (REF_XY[0], REF_XY[1] + 0.04), (0.1, 0.1, 0.05))
    assert judge(inside_footprint, reference, FACING_X).holding == ()


# --- stacking, support, containment ---------------------------------------------------------


def test_stacked_subject_forms_no_direction():
    """S resting on R's top height, even with its centre off R's footprint, is not left/right/... of R."""
    overhanging = cube((REF_XY[0], REF_XY[1] + 0.12), bottom=BOX.z_max)  # centre off the box, bottom at its top
    verdict = judge(overhanging, BOX, FACING_X)
    assert verdict.holding == ()
    assert all(verdict.scores[r] == 0.0 for r in DIRECTIONAL)
    on_it = cube(REF_XY, bottom=BOX.z_max)
    assert judge(on_it, BOX, FACING_X).holding == (Relation.ON_TOP,)


def test_reference_stacked_on_subject_forms_no_direction():
    """R standing on S (S below) forms no direction, and S is not on top of R."""
    base = on_table("base", REF_XY, (0.3, 0.3, 0.04))
    upper = on_table("upper", (REF_XY[0], REF_XY[1] - 0.1), (0.06, 0.06, 0.06), bottom=base.z_max)
    assert judge(base, upper, FACING_X).holding == ()
    assert judge(upper, base, FACING_X).holding == (Relation.ON_TOP,)


def test_floating_far_above_is_not_on_top():
    """S whose bottom is more than vertical_tolerance above R's top is not on top (and not beside)."""
    verdict = judge(cube(REF_XY, bottom=BOOK.z_max + CONFIG.vertical_tolerance + 0.005), BOOK, FACING_X)
    assert verdict.holding == ()
    assert judge(cube(REF_XY, bottom=BOOK.z_max + CONFIG.vertical_tolerance - 0.005), BOOK, FACING_X).holding == (
        Relation.ON_TOP,)


def test_on_top_needs_the_centre_on_the_footprint():
    """On top holds only while S's centre is over R's footprint."""
    half_x = 0.11
    assert judge(cube((REF_XY[0] + half_x - 0.01, 0.0), bottom=BOOK.z_max), BOOK, FACING_X).holding == (Relation.ON_TOP,)
    assert Relation.ON_TOP not in judge(cube((REF_XY[0] + half_x + 0.01, 0.0), bottom=BOOK.z_max), BOOK, FACING_X).holding


def test_on_top_score_is_larger_at_the_centre_than_near_the_border():
    """On-top centrality: 1.0 at the middle of R's top, just above 0.5 near its edge."""
    centre = judge(cube(REF_XY, bottom=BOOK.z_max), BOOK, FACING_X).scores[Relation.ON_TOP]
    border = judge(cube((REF_XY[0], REF_XY[1] + 0.075), bottom=BOOK.z_max), BOOK, FACING_X).scores[Relation.ON_TOP]
    assert centre == pytest.approx(1.0)
    assert 0.5 < border < centre
    assert border == pytest.approx(0.5 + 0.5 * (0.005 / 0.08))  # depth 5 mm of an inner radius of 8 cm


def test_inside_on_the_container_floor():
    """S resting on a container's floor with its centre in the interior is inside (and only inside)."""
    for xy in (REF_XY, (REF_XY[0] + 0.05, REF_XY[1] - 0.05)):
        assert judge(cube(xy, bottom=BOWL.interior.z_min, side=0.04), BOWL, FACING_X).holding == (Relation.INSIDE,)


def test_inside_score_is_larger_at_the_centre_of_the_interior():
    """Inside centrality: 1.0 at the interior's middle, lower near the wall, above 0.5 while inside."""
    floor = BOWL.interior.z_min
    centre = judge(cube(REF_XY, bottom=floor, side=0.02), BOWL, FACING_X).scores[Relation.INSIDE]
    near_wall = judge(cube((REF_XY[0] + 0.07, 0.0), bottom=floor, side=0.02), BOWL, FACING_X).scores[Relation.INSIDE]
    assert centre == pytest.approx(1.0)
    assert 0.5 < near_wall < centre


def test_inside_takes_precedence_over_on_top():
    """S within vertical_tolerance of a deep container's rim but below it by more than rim_margin is inside, not on top."""
    deep = container("bin", REF_XY, (0.26, 0.20, 0.12))
    bottom = deep.z_max - 0.01  # |dz| < vertical_tolerance, and more than rim_margin below the rim
    verdict = judge(cube(REF_XY, bottom=bottom), deep, FACING_X)
    assert verdict.holding == (Relation.INSIDE,)
    assert verdict.scores[Relation.ON_TOP] == 0.0


def test_resting_at_rim_height_is_on_top_not_inside():
    """S whose bottom is at the rim (or less than rim_margin below it) rests on the container: on top, not inside."""
    for below in (0.0, CONFIG.rim_margin / 2):
        verdict = judge(cube(REF_XY, bottom=BOWL.z_max - below, side=0.1), BOWL, FACING_X)
        assert verdict.holding == (Relation.ON_TOP,), below


def test_rim_height_beside_the_container_is_nothing():
    """At rim height with the centre outside the container's footprint, no relation holds (stacked, not beside)."""
    verdict = judge(cube((REF_XY[0], REF_XY[1] + 0.11), bottom=BOWL.z_max), BOWL, FACING_X)
    assert verdict.holding == ()


def test_inside_needs_the_centre_in_the_interior_and_the_bottom_not_below_the_floor():
    """Centre over the wall (outside the interior outline) or bottom below the container is not inside."""
    over_wall = cube((REF_XY[0] + 0.082, 0.0), bottom=BOWL.interior.z_min, side=0.02)
    assert Relation.INSIDE not in judge(over_wall, BOWL, FACING_X).holding
    below = cube(REF_XY, bottom=BOWL.z_min - CONFIG.vertical_tolerance - 0.01, side=0.02)
    assert judge(below, BOWL, FACING_X).holding == ()


def test_a_non_container_never_has_inside():
    """A reference without an interior scores 0 for inside at any height over its footprint."""
    for bottom in np.linspace(BOX.z_min, BOX.z_max + 0.03, 12):
        verdict = judge(cube(REF_XY, bottom=float(bottom), side=0.02), BOX, FACING_X)
        assert verdict.scores[Relation.INSIDE] == 0.0
        assert Relation.INSIDE not in verdict.holding


# --- symmetry and the whole definition over random pairs -------------------------------------


def test_left_right_and_front_behind_are_antisymmetric():
    """For equal boxes, A left of B iff B right of A, A in front of B iff B behind A, with equal scores."""
    rng = np.random.default_rng(11)
    opposite = {Relation.LEFT: Relation.RIGHT, Relation.RIGHT: Relation.LEFT,
                Relation.IN_FRONT: Relation.BEHIND, Relation.BEHIND: Relation.IN_FRONT}
    seen = set()
    for _ in range(150):
        size = tuple(rng.uniform(0.03, 0.15, 3))
        yaw = float(rng.uniform(-math.pi, math.pi))
        a = on_table("a", rng.uniform([0.3, -0.3], [0.7, 0.3]), size, yaw=yaw)
        b = on_table("b", rng.uniform([0.3, -0.3], [0.7, 0.3]), size, yaw=yaw)
        viewer = VIEWERS[rng.choice(list(VIEWERS))]
        ab, ba = judge(a, b, viewer), judge(b, a, viewer)
        for relation in DIRECTIONAL:
            assert ab.holds(relation) == ba.holds(opposite[relation])
            assert ab.scores[relation] == pytest.approx(ba.scores[opposite[relation]], abs=1e-9)
            if ab.holds(relation):
                seen.add(relation)
    assert seen == set(DIRECTIONAL)


def _footprint(box: OrientedBox) -> np.ndarray:
    """Upright box footprint computed directly from its centre, yaw and half extents (CCW)."""
    hx, hy = box.half_extents[:2]
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return box.center[:2] + local @ box.rotation[:2, :2].T


def _depth_inside(point, polygon) -> float:
    """OpenCV's signed distance: positive inside (an implementation independent of the oracle's)."""
    return cv2.pointPolygonTest(polygon.astype(np.float32).reshape(-1, 1, 2), (float(point[0]), float(point[1])), True)


def _segment_distance(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0, 1)
    return float(np.linalg.norm(p - (a + t * ab)))


def _gap(p: np.ndarray, q: np.ndarray) -> float:
    area, _ = cv2.intersectConvexConvex(p.astype(np.float32), q.astype(np.float32))
    if area > 1e-10:
        return 0.0
    return min(_segment_distance(v, poly[i], poly[(i + 1) % len(poly)])
               for src, poly in ((p, q), (q, p)) for v in src for i in range(len(poly)))


def _expected(subject: ObjectGeometry, reference: ObjectGeometry, viewer: ViewerFrame):
    """The module docstring's definitions, written out independently; None when a sample is too close to a threshold."""
    eps = 1e-5
    c = subject.box.center[:2]
    s_bottom, s_top = subject.box.center[2] - subject.box.half_extents[2], subject.box.center[2] + subject.box.half_extents[2]
    r_bottom, r_top = reference.box.center[2] - reference.box.half_extents[2], reference.box.center[2] + reference.box.half_extents[2]
    r_fp = _footprint(reference.box)
    in_footprint = _depth_inside(c, r_fp)
    # side by side: the heights overlap by more than the tolerance, or half the thinner height for thin items
    margin = min(CONFIG.vertical_tolerance, 0.5 * min(s_top - s_bottom, r_top - r_bottom))
    checks = [in_footprint, s_bottom - r_top - CONFIG.vertical_tolerance, s_bottom - r_top + CONFIG.vertical_tolerance,
              s_bottom - r_top + margin, r_bottom - s_top + margin]
    inside = False
    if reference.interior is not None:
        in_interior = _depth_inside(c, _footprint(reference.interior))
        checks += [in_interior, s_bottom - (r_top - CONFIG.rim_margin), s_bottom - (r_bottom - CONFIG.vertical_tolerance)]
        inside = in_interior > 0 and s_bottom < r_top - CONFIG.rim_margin and s_bottom >= r_bottom - CONFIG.vertical_tolerance
    on_top = abs(s_bottom - r_top) <= CONFIG.vertical_tolerance and in_footprint > 0 and not inside
    gap = _gap(_footprint(subject.box), r_fp)
    offset = c - reference.box.center[:2]
    angle = math.degrees(math.atan2(offset @ viewer.forward, offset @ viewer.right))
    checks += [gap - CONFIG.far_gap] + [((angle - b + 180) % 360) - 180 for b in (45, 135, -45, -135)]
    if min(abs(x) for x in checks) < eps:
        return None
    holding = set()
    if inside:
        holding.add(Relation.INSIDE)
    if on_top:
        holding.add(Relation.ON_TOP)
    side_by_side = s_bottom < r_top - margin and r_bottom < s_top - margin
    if side_by_side and not inside and not on_top and in_footprint < 0 and gap < CONFIG.far_gap:
        for relation, axis in AXIS_DEGREES.items():
            if abs((angle - axis + 180) % 360 - 180) < 45:
                holding.add(relation)
    return holding


def _random_pair(rng: np.random.Generator):
    ref_size = rng.uniform([0.06, 0.06, 0.02], [0.3, 0.3, 0.15])
    ref_yaw = float(rng.uniform(-math.pi, math.pi))
    ref_xy = rng.uniform([0.35, -0.2], [0.65, 0.2])
    if rng.random() < 0.4:
        reference = container("r", ref_xy, ref_size, wall=0.01, yaw=ref_yaw)
    else:
        reference = on_table("r", ref_xy, ref_size, yaw=ref_yaw)
    if rng.random() < 0.4:  # over the reference
        local = rng.uniform(-1, 1, 2) * reference.box.half_extents[:2] * 1.1
        xy = ref_xy + reference.box.rotation[:2, :2] @ local
    else:
        radius, angle = rng.uniform(0, 0.6), rng.uniform(-math.pi, math.pi)
        xy = ref_xy + radius * np.array([math.cos(angle), math.sin(angle)])
    level = rng.random()
    if level < 0.35:
        bottom = Z0
    elif level < 0.65:
        bottom = reference.z_max + rng.uniform(-0.03, 0.03)
    elif level < 0.9:
        bottom = Z0 + rng.uniform(-0.02, 0.03)
    else:
        bottom = Z0 + rng.uniform(0.0, 0.3)
    size = rng.uniform([0.02, 0.02, 0.02], [0.12, 0.12, 0.12])
    subject = on_table("s", xy, size, yaw=float(rng.uniform(-math.pi, math.pi)), bottom=float(bottom))
    viewer = ViewerFrame.facing(tuple(rng.normal(size=2))) if rng.random() < 0.5 else VIEWERS[rng.choice(list(VIEWERS))]
    return subject, reference, viewer


@pytest.mark.slow
def test_score_above_one_half_iff_the_definition_holds():
    """Over random pairs, score > 0.5 exactly for the relations an independent reading of the definitions gives."""
    rng = np.random.default_rng(2020)
    counts = {r: 0 for r in Relation}
    checked = 0
    for _ in range(600):
        subject, reference, viewer = _random_pair(rng)
        expected = _expected(subject, reference, viewer)
        if expected is None:
            continue
        checked += 1
        verdict = judge(subject, reference, viewer)
        above = {r for r, s in verdict.scores.items() if s > 0.5}
        assert above == expected, (subject, reference, viewer, verdict.scores)
        assert set(verdict.holding) == expected
        assert all(0.0 <= s <= 1.0 for s in verdict.scores.values())
        assert len(expected) <= 1  # the six relations exclude each other
        for r in expected:
            counts[r] += 1
    assert checked > 550
    assert all(n >= 15 for n in counts.values()), counts


# --- dense placement scores -------------------------------------------------------------------


def test_placement_scores_shape_and_channel_order():
    """placement_scores returns (6, ...) in the Relation channel order for points of any batch shape."""
    points = np.zeros((4, 5, 3))
    points[..., 0], points[..., 2] = REF_XY[0], Z0
    points[..., 1] = np.linspace(0.15, 0.2, 5)[None, :]  # left of the box
    scores = placement_scores(points, BOX, FACING_X)
    assert scores.shape == (len(Relation), 4, 5)
    assert (scores.argmax(axis=0) == Relation.LEFT.channel).all()
    flat = placement_scores(points.reshape(-1, 3), BOX, FACING_X)
    assert flat.shape == (6, 20)
    np.testing.assert_array_equal(flat.reshape(6, 4, 5), scores)
    one = placement_scores(np.array([REF_XY[0], REF_XY[1], BOX.z_max]), BOX, FACING_X)
    assert one.shape == (6,) and one.argmax() == Relation.ON_TOP.channel


@pytest.mark.slow
@pytest.mark.parametrize("reference_name", ["container", "support"])
def test_placement_scores_agree_with_judge_on_a_grid(reference_name):
    """A small box subject set down at grid points gets the same scores from judge as placement_scores gives there."""
    yaw = 0.3
    if reference_name == "container":
        reference = container("r", REF_XY, (0.22, 0.16, 0.08), yaw=yaw)
        levels = [Z0, reference.interior.z_min, reference.z_max]
    else:
        reference = on_table("r", REF_XY, (0.22, 0.16, 0.05), yaw=yaw, support=True)
        levels = [Z0, reference.z_max]
    r, h = 0.03, 0.05
    # grid offsets never equal in magnitude: no point lies exactly on a 45-degree sector boundary,
    # where the rounding of the box's centroid would decide
    xs = REF_XY[0] + np.linspace(-0.45, 0.45, 17) + 0.010
    ys = REF_XY[1] + np.linspace(-0.45, 0.45, 17) + 0.017
    points = np.array([[x, y, z] for z in levels for x in xs for y in ys])
    dense = placement_scores(points, reference, FACING_X, subject_radius=r, subject_height=h)
    ref_fp = reference.footprint()
    seen = set()
    compared = 0
    for i, (x, y, z) in enumerate(points):
        subject = on_table("s", (x, y), (2 * r, 2 * r, h), yaw=yaw, bottom=z)
        verdict = judge(subject, reference, FACING_X)
        single = np.array([verdict.scores[rel] for rel in Relation])
        for rel in (Relation.INSIDE, Relation.ON_TOP):
            assert single[rel.channel] == pytest.approx(dense[rel.channel, i], abs=1e-9)
        box_gap = polygon_gap(subject.footprint(), ref_fp)
        disc_gap = max(float(signed_distance_to_polygon(np.array([[x, y]]), ref_fp)[0]) - r, 0.0)
        if abs(box_gap - disc_gap) < 1e-9 or max(box_gap, disc_gap) <= CONFIG.near_gap:
            np.testing.assert_allclose(single, dense[:, i], atol=1e-9)
            compared += 1
        if (box_gap < CONFIG.far_gap) == (disc_gap < CONFIG.far_gap):
            assert set(verdict.holding) == {rel for rel in Relation if dense[rel.channel, i] > 0.5}
        seen.update(verdict.holding)
    assert compared > len(points) // 3
    expected = set(Relation) if reference_name == "container" else set(Relation) - {Relation.INSIDE}
    assert seen == expected


def test_judgement_json_uses_canonical_ids():
    """RelationJudgement.to_json lists holding relations and all six scores by their canonical ids."""
    subject, reference = canonical_pair(Relation.IN_FRONT)
    data = judge(subject, reference, FACING_X).to_json()
    assert data["subject"] == "cube" and data["reference"] == "box"
    assert data["relations"] == ["in_front"]
    assert list(data["scores"]) == ["inside", "left", "right", "in_front", "behind", "on_top"]
