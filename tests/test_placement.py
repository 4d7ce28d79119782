"""The placement sampler: oracle heatmaps, the physical mask, and drawing candidates."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.perception.boxes import boxes_from_segmentation
from assistant.pipeline.scene_knowledge import scene_model
from assistant.placement.heatmaps import OracleHeatmaps
from assistant.placement.sampler import NoPlacementError, placement_mask, sample_candidates
from assistant.relation import Relation
from assistant.scene.camera import CameraSettings
from assistant.scene.geometry import ObjectGeometry, OrientedBox, polygon_gap
from assistant.scene.relations import ViewerFrame, judge
from assistant.scene.scene_file import parse_scene


@pytest.fixture(scope="module")
def scene():
    spec = parse_scene({"objects": [
        {"name": "book", "position": [0.5, 0.1]},
        {"name": "bowl", "position": [0.45, -0.15]},
        {"name": "can", "position": [0.62, 0.0]},
    ], "viewpoint": "high"})
    world = spec.build(camera=CameraSettings(160, 120))
    observation = world.render(spec.viewpoint)
    boxes = boxes_from_segmentation(observation.segmentation, {n: h.body for n, h in world.objects.items()})
    yield world, observation, boxes
    world.close()


@pytest.fixture(scope="module")
def perceived(scene):
    """The scene as the camera's model holds it (the default knowledge of the sampler)."""
    world, observation, _ = scene
    return scene_model(world, observation, "perceived")


@pytest.fixture(scope="module")
def knowledge(scene, perceived):
    """`knowledge(kind)`: the perceived model, or the oracle's exact geometry in the same type."""
    world, observation, _ = scene
    models = {"perceived": perceived, "oracle": scene_model(world, observation, "oracle")}
    return models.__getitem__


@pytest.mark.parametrize("kind", ["perceived", "oracle"])
@pytest.mark.parametrize("relation", list(Relation))
def test_candidates_form_the_relation_and_are_free(scene, knowledge, relation, kind):
    """Every drawn candidate, with a small object set down there, forms the relation and touches nothing else,
    with the perceived scene model as with the exact geometry."""
    world, observation, boxes = scene
    reference = "bowl" if relation is Relation.INSIDE else "book"
    heatmaps = OracleHeatmaps(world).predict(observation, reference, boxes[reference][0])
    mask, points = placement_mask(knowledge(kind), reference, relation, held_radius=0.025)
    candidates = sample_candidates(heatmaps.of(relation), mask, points, np.random.default_rng(0), count=8)
    assert len(candidates) == 8
    assert len({c.pixel for c in candidates}) == 8
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    for candidate in candidates:
        x, y, z = candidate.point
        subject = ObjectGeometry("held", OrientedBox.upright((x, y, z + 0.025), (0.05, 0.05, 0.05)))
        assert judge(subject, world.geometry(reference), viewer).holds(relation)
        for other in world.objects:
            if other != reference:
                assert polygon_gap(subject.footprint(), world.geometry(other).footprint()) > 0.0


def test_inside_a_non_container_is_refused_with_the_reason(scene, perceived):
    """Asking for "inside the book" raises NoPlacementError that says the map is empty."""
    world, observation, boxes = scene
    heatmaps = OracleHeatmaps(world).predict(observation, "book", boxes["book"][0])
    mask, points = placement_mask(perceived, "book", Relation.INSIDE, held_radius=0.025)
    with pytest.raises(NoPlacementError, match="no support anywhere"):
        sample_candidates(heatmaps.of(Relation.INSIDE), mask, points, np.random.default_rng(0))


def test_reachability_limits_the_candidates(scene, perceived):
    """With a reach limit in x, no candidate lies beyond it; with no reach at all, the error says so."""
    world, observation, boxes = scene
    heatmaps = OracleHeatmaps(world).predict(observation, "book", boxes["book"][0])
    mask, points = placement_mask(perceived, "book", Relation.LEFT, held_radius=0.025,
                                  reachable=lambda p: p[:, 0] < 0.5)
    for candidate in sample_candidates(heatmaps.of(Relation.LEFT), mask, points, np.random.default_rng(1)):
        assert candidate.point[0] < 0.5
    nothing, points = placement_mask(perceived, "book", Relation.LEFT, held_radius=0.025,
                                     reachable=lambda p: np.zeros(len(p), bool))
    with pytest.raises(NoPlacementError, match="out of the arm's reach"):
        sample_candidates(heatmaps.of(Relation.LEFT), nothing, points, np.random.default_rng(1))


def test_too_large_an_object_does_not_fit_on_a_small_top(scene, perceived):
    """A held object wider than the can's top cannot go on top of the can."""
    world, observation, boxes = scene
    heatmaps = OracleHeatmaps(world).predict(observation, "can", boxes["can"][0])
    mask, points = placement_mask(perceived, "can", Relation.ON_TOP, held_radius=0.08)
    with pytest.raises(NoPlacementError, match="does not fit"):
        sample_candidates(heatmaps.of(Relation.ON_TOP), mask, points, np.random.default_rng(0))


def test_the_nearness_prior_keeps_candidates_beside_the_reference(scene, perceived):
    """With a flat "left" map, candidates drawn with `near` lie closer to the reference than without."""
    world, observation, boxes = scene
    mask, points = placement_mask(perceived, "book", Relation.LEFT, held_radius=0.025)
    flat = np.where(mask.allowed, 1.0, 0.0)
    centre = tuple(world.geometry("book").box.center[:2])

    def mean_distance(**kw) -> float:
        found = sample_candidates(flat, mask, points, np.random.default_rng(3), count=30, **kw)
        return float(np.mean([np.hypot(c.point[0] - centre[0], c.point[1] - centre[1]) for c in found]))

    assert mean_distance(near=centre, near_scale=0.05) < 0.7 * mean_distance()


def test_beside_reference_keeps_points_within_the_gap_of_the_seen_footprint():
    """A 10 cm square reference seen from above: points up to 30 cm from its edge stay, farther ones go."""
    from assistant.placement.sampler import beside_reference

    ys, xs = np.mgrid[-0.6:0.6:0.01, -0.6:0.6:0.01]
    points = np.stack([xs, ys, np.zeros_like(xs)], axis=-1)
    square = points[(np.abs(xs) <= 0.05) & (np.abs(ys) <= 0.05)]
    keep = beside_reference(points, square, max_gap=0.35, held_radius=0.05)
    gap = np.hypot(np.maximum(np.abs(xs) - 0.05, 0), np.maximum(np.abs(ys) - 0.05, 0))
    assert keep[gap < 0.28].all() and not keep[gap > 0.31].any()
    assert beside_reference(points, square[:2], 0.35, 0.05).all()  # too little seen: no limit


def test_candidates_come_back_most_likely_first(scene, perceived):
    """The arm tries the clearest drawn spot first: probabilities never increase along the list."""
    world, observation, boxes = scene
    heatmaps = OracleHeatmaps(world).predict(observation, "book", boxes["book"][0])
    mask, points = placement_mask(perceived, "book", Relation.RIGHT, held_radius=0.025)
    found = sample_candidates(heatmaps.of(Relation.RIGHT), mask, points, np.random.default_rng(5), count=20)
    probabilities = [c.probability for c in found]
    assert len(found) == 20 and probabilities == sorted(probabilities, reverse=True)
    assert probabilities[0] > probabilities[-1]


def test_the_seen_footprint_centre_is_not_pulled_towards_the_camera(scene):
    """The book as the depth camera sees it: its rectangle's centre lies within 2 cm of the true centre."""
    from assistant.perception.projection import depth_image_to_world
    from assistant.placement.sampler import SeenFootprint

    world, observation, _ = scene
    points = depth_image_to_world(observation.depth, observation.intrinsics, observation.world_T_camera)
    seen = points[observation.segmentation == world.objects["book"].body]
    footprint = SeenFootprint.of(seen)
    true_centre = world.geometry("book").box.center[:2]
    assert np.hypot(*(np.array(footprint.center) - true_centre)) < 0.02
    assert sorted(footprint.size) == pytest.approx(sorted(world.objects["book"].extents[:2]), abs=0.02)
    assert SeenFootprint.of(seen[:2]) is None
