"""The perceived scene model: table plane, footprints against the truth, tops, interiors, unseen references."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from assistant.perception.scene_model import (
    CannotSeeError,
    PerceptionSettings,
    fit_table_plane,
    perceive,
    shadow_points,
)
from assistant.pipeline.perception_bench import footprint_errors, trace_from_above, true_outline
from assistant.pipeline.run import default_scene
from assistant.pipeline.scene_knowledge import detector_labels
from assistant.scene.geometry import signed_distance_to_polygon
from assistant.scene.scene_file import parse_scene
from assistant.scene.sensing import SensorSettings, sense, specular_bodies
from assistant.scene.world import TABLE_HEIGHT

FOOTPRINT_TOLERANCE = 0.005
"""Metres the true footprint may reach outside the perceived (conservative) one: a pixel and a half
at the table's distance (320 x 240 frame)."""
AREA_LIMIT = 3.5
"""The conservative footprint may be this many times the true area (small objects seen from low)."""


def _frame(spec, **kw):
    world = spec.build(**kw)
    observation = world.render(spec.viewpoint)
    return world, observation


def test_a_tilted_plane_is_found_among_outliers():
    """RANSAC finds a plane tilted by 4 degrees under 40 % scattered points, normal within 0.2 degrees."""
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.5, 0.5, size=(3000, 2))
    tilt = math.radians(4.0)
    z = 0.7 + xy[:, 0] * math.tan(tilt) + rng.normal(0, 0.001, len(xy))
    plane_points = np.column_stack([xy, z])
    outliers = rng.uniform([-0.5, -0.5, 0.7], [0.5, 0.5, 0.9], size=(2000, 3))
    plane = fit_table_plane(np.concatenate([plane_points, outliers]))
    assert plane.tilt_degrees == pytest.approx(4.0, abs=0.2)
    assert float(plane.z_at(np.array([0.0, 0.0]))) == pytest.approx(0.7, abs=0.002)


@pytest.mark.parametrize("noise", ["none", "kinect"])
def test_the_table_plane_is_level_at_the_table_height(noise):
    """The default scene's table: normal within 0.5 degree of up, height within 3 mm (with Kinect noise too)."""
    spec = default_scene()
    world, truth = _frame(spec)
    try:
        observation = sense(truth, SensorSettings(noise), 0, specular_bodies(world))
        scene = perceive(observation, detector_labels(world, observation))
    finally:
        world.close()
    assert scene.plane.tilt_degrees < 0.5
    assert float(scene.plane.z_at(np.array([0.5, 0.0]))) == pytest.approx(TABLE_HEIGHT, abs=0.003)
    assert scene.table_pixels.sum() > 0.3 * scene.table_pixels.size


SINGLE_OBJECTS = ["box", "bowl", "ball", "bottle", "duck", "can", "basket", "mug", "teddy bear"]


@pytest.mark.slow
@pytest.mark.parametrize("viewpoint", ["oblique", "high"])
@pytest.mark.parametrize("name", SINGLE_OBJECTS)
def test_a_lone_object_is_perceived_within_tolerance(name, viewpoint):
    """One object in the middle of the table: its true footprint lies within the tolerance of the perceived
    one, which is not absurdly larger; its height is within 1 cm of its top's."""
    spec = parse_scene({"objects": [{"name": name, "position": [0.5, 0.02], "yaw": 0.4}], "viewpoint": viewpoint})
    world, observation = _frame(spec)
    try:
        scene = perceive(observation, detector_labels(world, observation))
        (error,) = footprint_errors(world, scene)
        top = trace_from_above(world, name).top_z
    finally:
        world.close()
    assert error.max_outside <= FOOTPRINT_TOLERANCE, error
    assert error.covered >= 0.98 and error.area_ratio <= AREA_LIMIT, error
    assert scene.objects[name].height == pytest.approx(top - TABLE_HEIGHT, abs=0.01)


@pytest.mark.slow
def test_an_object_hidden_in_part_behind_another_is_still_covered():
    """In the default scene the box hides part of the book: the seen points alone miss centimetres of it,
    the conservative footprint (occlusion edges continued) covers it within the tolerance."""
    world, observation = _frame(default_scene())
    try:
        scene = perceive(observation, detector_labels(world, observation))
        errors = {e.name: e for e in footprint_errors(world, scene)}
    finally:
        world.close()
    assert errors["book"].seen_max_outside > 0.02
    for error in errors.values():
        assert error.max_outside <= FOOTPRINT_TOLERANCE, error


def test_a_container_interior_is_seen_through_its_opening():
    """The bowl seen from the high viewpoint: its opening lies inside its true outline, its floor is found
    within 1.5 cm, and every interior point used as a target lies inside the opening."""
    spec = parse_scene({"objects": [{"name": "bowl", "position": [0.5, 0.0]}], "viewpoint": "high"})
    world, observation = _frame(spec)
    try:
        scene = perceive(observation, detector_labels(world, observation))
        outline = true_outline(world, "bowl")
        floor = world.geometry("bowl").interior.z_min
    finally:
        world.close()
    interior = scene.objects["bowl"].interior
    assert interior is not None and len(interior.pixels) > 50
    assert signed_distance_to_polygon(interior.opening, outline).max() <= 0.0
    assert interior.floor_z == pytest.approx(floor, abs=0.015)
    assert scene.objects["bowl"].top_z > interior.floor_z + 0.03


def test_the_shadow_grows_with_height_and_stops_at_the_cap():
    """A point on the table casts no shadow; one 5 cm up, seen from 60 cm up 1 m away, 9 cm: capped to 3 cm."""
    camera = np.array([0.0, 0.0, 0.6])
    xy = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    moved = shadow_points(xy, np.array([0.0, 0.05, 0.01]), camera, 0.6, cap=0.03)
    assert moved[0] == pytest.approx([1.0, 0.0])
    assert moved[1] == pytest.approx([1.03, 0.0])
    assert moved[2] == pytest.approx([1.0 + 0.01 / 0.59, 0.0])


HIDDEN_CUBE = {"objects": [{"name": "box", "position": [0.45, 0.0]}, {"name": "cube", "position": [0.58, 0.0]}],
               "viewpoint": "oblique"}
"""A cube right behind the box, as seen from the oblique viewpoint: the box hides it."""


def test_an_unseen_object_is_named_in_the_error():
    """The cube behind the box is not in the model; asking for it says "I cannot see the cube from here" (exit 8)."""
    world, observation = _frame(parse_scene(HIDDEN_CUBE))
    try:
        scene = perceive(observation, detector_labels(world, observation))
    finally:
        world.close()
    assert "cube" not in scene.objects and "box" in scene.objects
    with pytest.raises(CannotSeeError, match="I cannot see the cube from here") as raised:
        scene.require("cube")
    assert raised.value.exit_code == 8


def test_an_object_with_too_few_pixels_is_occluded_beyond_use():
    """Below `min_pixels` visible pixels an object is not used, and the error says how little of it shows."""
    world, observation = _frame(default_scene())
    try:
        labels = detector_labels(world, observation)
        scene = perceive(observation, labels, settings=PerceptionSettings(min_pixels=600))
    finally:
        world.close()
    assert "can" in scene.unusable and "can" not in scene.objects
    with pytest.raises(CannotSeeError, match=r"I cannot see the can from here \(only \d+ pixels of it"):
        scene.require("can")


def test_depth_holes_are_left_out():
    """Pixels without depth (NaN or 0) never become points, tops or table surface."""
    world, observation = _frame(default_scene())
    try:
        depth = observation.depth.copy()
        depth[::3, ::2] = np.nan
        depth[1::5, 1::3] = 0.0
        holes = replace(observation, depth=depth)
        scene = perceive(holes, detector_labels(world, holes))
    finally:
        world.close()
    missing = ~(np.isfinite(depth) & (depth > 0))
    assert not scene.table_pixels[missing].any()
    for obj in scene.objects.values():
        assert np.isfinite(obj.points).all()
        assert not missing.reshape(-1)[obj.top_pixels].any()


LONE_DOMINO = {"objects": [{"name": "domino", "position": [0.5, 0.02], "yaw": 0.4}], "viewpoint": "oblique"}


def _without_depth(observation, body, keep, seed=0):
    """`observation` with all but a `keep` share of `body`'s depth pixels missing (NaN), as on a black surface."""
    rng = np.random.default_rng(seed)
    depth = observation.depth.copy()
    pixels = np.flatnonzero(observation.segmentation.reshape(-1) == body)
    lost = rng.choice(pixels, size=len(pixels) - int(round(keep * len(pixels))), replace=False)
    depth.reshape(-1)[lost] = np.nan
    return replace(observation, depth=depth), len(pixels)


def test_an_object_that_lost_most_of_its_depth_is_still_perceived():
    """A domino that keeps a fifth of its depth (black plastic under a Kinect): its mask is large enough, so it
    is perceived from the pixels with depth; its lost pixels, at their nearest seen neighbour's depth, keep the
    footprint covering the truth (the seen points alone miss more), and no target pixel lacks depth."""
    world, full = _frame(parse_scene(LONE_DOMINO))
    try:
        body = world.objects["domino"].body
        observation, mask = _without_depth(full, body, keep=0.2)
        labels = detector_labels(world, observation)
        settings = PerceptionSettings()
        assert mask >= settings.min_pixels and int(round(0.2 * mask)) < settings.min_pixels
        scene = perceive(observation, labels, settings=settings)
        (error,) = footprint_errors(world, scene)
        unfilled = perceive(observation, labels, settings=replace(settings, fill_radius=0.0))
        (unfilled_error,) = footprint_errors(world, unfilled)
    finally:
        world.close()
    domino = scene.require("domino")
    assert error.max_outside <= FOOTPRINT_TOLERANCE, error
    assert error.covered >= 0.98 and error.area_ratio <= AREA_LIMIT, error
    assert unfilled_error.covered < error.covered
    assert np.isfinite(observation.depth.reshape(-1)[domino.pixels]).all()
    assert np.isfinite(observation.depth.reshape(-1)[domino.top_pixels]).all()


def test_an_object_whose_depth_is_lost_says_so():
    """A domino in full view with (almost) no depth left cannot be located: "I cannot see the domino", exit 8,
    saying its pixels show but lack depth."""
    world, full = _frame(parse_scene(LONE_DOMINO))
    try:
        observation, mask = _without_depth(full, world.objects["domino"].body, keep=0.05)
        scene = perceive(observation, detector_labels(world, observation))
    finally:
        world.close()
    assert "domino" not in scene.objects and scene.unusable["domino"] == mask
    with pytest.raises(CannotSeeError, match=r"I cannot see the domino from here \(its \d+ pixels show, but only "
                       r"\d+ of them have depth") as raised:
        scene.require("domino")
    assert raised.value.exit_code == 8


def test_a_border_pixel_with_the_depth_behind_it_does_not_stretch_the_footprint():
    """Lateral noise can give the top of a bottle's neck the depth of the surface 22 cm behind it. Those pixels
    differ from their neighbours on the bottle by far more than `outlier_depth` and are left out, so the
    footprint stays within the tolerance of the truth; kept, they stretch it several times."""
    spec = parse_scene({"objects": [{"name": "bottle", "position": [0.5, 0.02]}], "viewpoint": "oblique"})
    world, observation = _frame(spec)
    try:
        width = observation.segmentation.shape[1]
        mask = np.flatnonzero(observation.segmentation.reshape(-1) == world.objects["bottle"].body)
        v, u = np.divmod(mask, width)
        top = mask[v == v.min()][:2]  # the neck's top row, as the sensor shifted it
        depth = observation.depth.copy()
        depth.reshape(-1)[top] += 0.22
        shifted = replace(observation, depth=depth)
        labels = detector_labels(world, shifted)
        scene = perceive(shifted, labels)
        (error,) = footprint_errors(world, scene)
        (kept,) = footprint_errors(world, perceive(shifted, labels, settings=PerceptionSettings(outlier_depth=np.inf)))
        (clean,) = footprint_errors(world, perceive(observation, labels))
    finally:
        world.close()
    assert not np.isin(top, scene.objects["bottle"].pixels).any()
    assert error.max_outside <= FOOTPRINT_TOLERANCE and error.area_ratio <= AREA_LIMIT, error
    assert error.area_ratio == pytest.approx(clean.area_ratio, rel=0.05)
    assert kept.area_ratio > 2 * clean.area_ratio


def test_rays_that_hit_nothing_are_no_table():
    """Where the renderer's rays hit nothing the frame holds its far plane (4 m); beyond the camera's
    range that is no measurement, so the table seen stays on the table (else the planning scene's
    table slab reaches metres past it, into the PR2 standing across the table)."""
    from assistant.scene.world import TABLE_TOP_CENTER, TABLE_TOP_SIZE

    spec = default_scene()
    world, truth = _frame(spec)
    try:
        labels = detector_labels(world, truth)
    finally:
        world.close()
    assert (truth.depth > 3.9).any()  # the top rows see past the floor's end
    lo = np.asarray(TABLE_TOP_CENTER) - np.asarray(TABLE_TOP_SIZE) / 2 - 0.02
    hi = np.asarray(TABLE_TOP_CENTER) + np.asarray(TABLE_TOP_SIZE) / 2 + 0.02
    scene = perceive(truth, labels)
    assert (scene.table_outline >= lo).all() and (scene.table_outline <= hi).all()
    assert (scene.points[scene.table_pixels][:, :2] <= hi).all()
    unlimited = perceive(truth, labels, settings=replace(PerceptionSettings(), max_depth=10.0))
    assert (unlimited.points[unlimited.table_pixels][:, :2] > hi + 1.0).any()  # the band that would join it


def test_a_few_noisy_points_past_the_table_edge_do_not_move_its_outline():
    """The outline comes from the interior of the table's mask: a border pixel whose noisy depth lands
    centimetres past the edge (where a robot may stand) leaves the outline on the table."""
    from assistant.perception.scene_model import table_outline_of

    rows, cols = np.mgrid[0:40, 0:60]
    points = np.stack([cols * 0.01, rows * 0.01, np.zeros_like(rows, float)], axis=-1)  # 1 cm a pixel
    table = (rows >= 5) & (rows < 35) & (cols >= 5) & (cols < 55)
    points[20, 54, 0] = 0.60  # a border pixel 6 cm past the edge (x = 0.54)
    outline = table_outline_of(table, points)
    assert outline[:, 0].max() <= 0.54 and outline[:, 0].min() >= 0.05
    assert outline[:, 1].max() >= 0.33  # one pixel in from the border, no more
