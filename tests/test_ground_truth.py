"""Ground-truth placement distributions: regions from the oracle, synthetic annotators, the fixed kernel."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assistant.dataset.ground_truth import (
    ANNOTATORS, ImageGroundTruth, annotate_image, distribution_from_points, placement_region, respray, spray,
)
from assistant.perception.boxes import boxes_from_segmentation
from assistant.perception.projection import world_to_pixels
from assistant.relation import Relation
from assistant.scene.camera import CameraSettings
from assistant.scene.relations import ViewerFrame
from assistant.scene.scene_file import parse_scene
from assistant.scene.world import TABLE_HEIGHT


@pytest.fixture(scope="module")
def bowl_scene():
    """A bowl alone in the middle of the table, seen from the high viewpoint."""
    spec = parse_scene({"objects": [{"name": "bowl", "position": [0.5, 0.0]}], "viewpoint": "high"})
    world = spec.build(camera=CameraSettings(160, 120))
    observation = world.render(spec.viewpoint)
    yield world, observation
    world.close()


def _region(world, observation):
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    return placement_region(observation, world.geometry("bowl"), world.objects["bowl"].body, world.table, viewer)


def test_regions_lie_where_the_definitions_say(bowl_scene):
    """Left of the bowl is to the image left, behind is above it, inside is on the bowl itself."""
    world, observation = bowl_scene
    scores = _region(world, observation)
    u, v, _ = world_to_pixels(np.array([0.5, 0.0, TABLE_HEIGHT]), observation.intrinsics, observation.world_T_camera)
    bowl_pixels = observation.segmentation == world.objects["bowl"].body
    for relation in Relation:
        assert (scores[relation.channel] > 0.5).any(), relation
    rows, cols = np.mgrid[0:120, 0:160]

    def mean_pixel(relation):
        holds = scores[relation.channel] > 0.5
        return cols[holds].mean(), rows[holds].mean()

    assert mean_pixel(Relation.LEFT)[0] < u < mean_pixel(Relation.RIGHT)[0]
    assert mean_pixel(Relation.BEHIND)[1] < v < mean_pixel(Relation.IN_FRONT)[1]
    assert bowl_pixels[scores[Relation.INSIDE.channel] > 0.5].all(), "inside only on the bowl's own pixels"
    holding = (scores > 0.5).sum(axis=0)
    assert holding.max() == 1, "at most one relation holds at a pixel"


def test_annotators_spray_only_into_the_region_and_differ(bowl_scene):
    """Every sprayed point lies where the relation holds; the three annotators have different habits."""
    world, observation = bowl_scene
    scores = _region(world, observation)[Relation.LEFT.channel]
    rng = np.random.default_rng(0)
    spreads = []
    for annotator in ANNOTATORS:
        points = spray(scores, annotator, (80.0, 60.0), 15.0, rng)
        assert len(points) > 20
        assert (scores[points[:, 1], points[:, 0]] > 0.5).all()
        spreads.append(points.std(axis=0).sum())
    assert len(set(np.round(spreads, 3))) == 3


def test_distribution_is_normalised_and_smooth():
    """Points convolved with the fixed kernel sum to one and peak at the points."""
    points = np.array([[40, 30], [41, 30], [40, 31]], np.int16)
    dist = distribution_from_points(points, 60, 80)
    assert dist.sum() == pytest.approx(1.0, abs=1e-5)
    assert np.unravel_index(dist.argmax(), dist.shape) in {(30, 40), (30, 41), (31, 40)}
    assert (dist > 0).sum() > 50
    assert distribution_from_points(np.zeros((0, 2), np.int16), 60, 80).sum() == 0


def test_image_ground_truth_round_trips(bowl_scene, tmp_path):
    """annotate_image -> save -> load keeps regions, points and their owners."""
    world, observation = bowl_scene
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    boxes = boxes_from_segmentation(observation.segmentation, {"bowl": world.objects["bowl"].body})
    box, _ = boxes["bowl"]
    truth = annotate_image(observation, {"bowl": (world.geometry("bowl"), world.objects["bowl"].body, box.center, 20.0)},
                           world.table, viewer, np.random.default_rng(1))
    truth.save(tmp_path / "gt.npz")
    loaded = ImageGroundTruth.load(tmp_path / "gt.npz")
    assert loaded.references == ("bowl",)
    np.testing.assert_array_equal(loaded.scores, truth.scores)
    np.testing.assert_array_equal(loaded.points, truth.points)
    for relation in Relation:
        d = loaded.distribution("bowl", relation)
        assert d.sum() == pytest.approx(1.0, abs=1e-4)
        assert loaded.region("bowl", relation)[loaded.annotator_points("bowl", relation)[:, 1],
                                               loaded.annotator_points("bowl", relation)[:, 0]].all()


def test_respray_is_another_sitting_of_the_same_annotators(bowl_scene):
    """Re-spraying from the stored scores: same regions, other dice, overlapping but not equal."""
    world, observation = bowl_scene
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    box, _ = boxes_from_segmentation(observation.segmentation, {"bowl": world.objects["bowl"].body})["bowl"]
    truth = annotate_image(observation, {"bowl": (world.geometry("bowl"), world.objects["bowl"].body, box.center, 20.0)},
                           world.table, viewer, np.random.default_rng(1))
    again = respray(truth, "bowl", box.center, 20.0, np.random.default_rng(2))
    assert again.shape == (6, 120, 160)
    for relation in Relation:
        first = truth.distribution("bowl", relation)
        second = again[relation.channel]
        assert second.sum() == pytest.approx(1.0, abs=1e-4)
        assert not np.allclose(first, second)
        # both sittings put their mass into the relation's region (blurred by the kernel)
        near_region = cv2.dilate(truth.region("bowl", relation).astype(np.uint8), np.ones((37, 37), np.uint8)) > 0
        assert second[near_region].sum() > 0.98  # 3 kernel sigmas around the region
        assert np.minimum(first, second).sum() > 0.2  # the same habits: the two sittings overlap
    same = respray(truth, "bowl", box.center, 20.0, np.random.default_rng(2))
    np.testing.assert_array_equal(same, again)
