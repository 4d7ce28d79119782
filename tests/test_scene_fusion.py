"""Two looks at one table: an object that stayed put keeps the tighter footprint, one that moved does not, one
hidden since is remembered and one gone is forgotten."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.perception.fusion import fuse, hidden_in, intersect_convex, stayed_put
from assistant.perception.polygons import polygon_area
from assistant.perception.scene_model import perceive
from assistant.pipeline.perception_bench import footprint_errors
from assistant.pipeline.scene_knowledge import detector_labels
from assistant.scene.scene_file import parse_scene

FOOTPRINT_TOLERANCE = 0.005
"""As in the scene model's tests: metres the true footprint may reach outside the perceived one."""
MUG = {"name": "mug", "position": [0.552, -0.275], "yaw": 0.0}
SPONGE_AWAY = {"name": "sponge", "position": [0.45, 0.2], "yaw": 0.3}
SPONGE_IN_FRONT = {"name": "sponge", "position": [0.473, -0.34], "yaw": 0.3}
"""Between the camera and the mug: it hides the mug's lower front, whose outline then continues behind it."""


def _look(*objects):
    spec = parse_scene({"objects": list(objects)})
    world = spec.build()
    observation = world.render(spec.viewpoint)
    return world, perceive(observation, detector_labels(world, observation))


@pytest.fixture(scope="module")
def looks():
    worlds, scenes = zip(_look(MUG, SPONGE_AWAY), _look(MUG, SPONGE_IN_FRONT),
                         _look({**MUG, "position": [0.60, -0.275]}, SPONGE_IN_FRONT))
    yield dict(zip(("whole", "hidden", "moved"), zip(worlds, scenes)))
    for world in worlds:
        world.close()


def test_an_unmoved_object_hidden_in_part_keeps_the_footprint_seen_whole(looks):
    """The sponge put in front of the mug grows the mug's footprint in the new frame (its outline continues behind
    the sponge); fused with the frame that saw it whole, the footprint is no larger than that one's and still
    covers the true mug."""
    (_, whole), (world, hidden) = looks["whole"], looks["hidden"]
    grown = polygon_area(hidden.objects["mug"].footprint)
    assert grown > 1.1 * polygon_area(whole.objects["mug"].footprint)
    fused = fuse(whole, hidden, touched={"sponge"})
    narrowed = polygon_area(fused.objects["mug"].footprint)
    assert narrowed <= polygon_area(whole.objects["mug"].footprint) + 1e-9
    assert narrowed < 0.9 * grown
    (error,) = [e for e in footprint_errors(world, fused) if e.name == "mug"]
    assert error.max_outside <= FOOTPRINT_TOLERANCE, error
    # the touched sponge comes from the new frame alone, as does everything else about the mug
    assert fused.objects["sponge"] is hidden.objects["sponge"]
    assert np.array_equal(fused.objects["mug"].points, hidden.objects["mug"].points)


def test_an_object_that_moved_is_taken_from_the_new_frame(looks):
    """The mug 5 cm farther on: the frames disagree about it, so its new footprint stands as it is."""
    (_, whole), (_, moved) = looks["whole"], looks["moved"]
    assert not stayed_put(whole.objects["mug"], moved.objects["mug"])
    fused = fuse(whole, moved)
    assert fused.objects["mug"] is moved.objects["mug"]
    assert fused.objects["sponge"] is moved.objects["sponge"]  # it moved too, untouched or not


def test_what_the_arm_touched_is_taken_from_the_new_frame(looks):
    """An object the arm moved since the earlier look, or one of its class, is not narrowed even where the frames
    agree on it."""
    (_, whole), (_, hidden) = looks["whole"], looks["hidden"]
    assert stayed_put(whole.objects["mug"], hidden.objects["mug"])
    fused = fuse(whole, hidden, touched={"mug"})
    assert fused.objects["mug"] is hidden.objects["mug"]


def test_the_simulators_geometry_is_never_fused(looks):
    """The oracle's exact scene is no frame: fusing with it changes nothing."""
    from dataclasses import replace

    (_, whole), (_, hidden) = looks["whole"], looks["hidden"]
    oracle = replace(hidden, source="oracle")
    assert fuse(whole, oracle) is oracle


DOMINO = {"name": "domino", "position": [0.552, -0.275], "yaw": 0.0}
BOOK_IN_FRONT = {"name": "book", "position": [0.48, -0.32]}
"""Between the camera and the domino lying flat: not a pixel of the domino shows past it."""


@pytest.fixture(scope="module")
def domino_looks():
    looked = {}
    for label, objects in (("whole", (DOMINO, SPONGE_AWAY)), ("hidden", (DOMINO, BOOK_IN_FRONT)),
                           ("gone", (BOOK_IN_FRONT | {"position": [0.45, 0.2]},))):
        world, scene = _look(*objects)
        world.close()
        looked[label] = scene
    return looked


def test_an_object_hidden_since_the_earlier_look_is_remembered_without_a_surface(domino_looks):
    """The book set down in front of the domino hides it from the new frame; the domino is kept from the look that
    saw it, marked remembered, with the footprint it had and no top to set anything on."""
    whole, hidden = domino_looks["whole"], domino_looks["hidden"]
    assert "domino" not in hidden.objects
    assert hidden_in(hidden, whole, whole.objects["domino"])
    fused = fuse(whole, hidden, touched={"book"})
    kept = fused.objects["domino"]
    assert kept.remembered and not hidden.objects["book"].remembered
    assert np.array_equal(kept.footprint, whole.objects["domino"].footprint)
    assert len(kept.top_pixels) == 0 and len(whole.objects["domino"].top_pixels) > 0
    assert fused.objects["book"] is hidden.objects["book"]
    # still hidden at the next look: still remembered, from the look that saw it
    again = fuse(fused, hidden)
    assert again.objects["domino"].remembered
    assert np.array_equal(again.objects["domino"].points, whole.objects["domino"].points)


def test_an_object_whose_place_the_new_frame_sees_is_forgotten(domino_looks):
    """The domino taken away: the new frame sees the table where it lay, so it is gone, not hidden."""
    whole, gone = domino_looks["whole"], domino_looks["gone"]
    assert not hidden_in(gone, whole, whole.objects["domino"])
    assert "domino" not in fuse(whole, gone).objects


def test_a_hidden_object_of_a_class_the_arm_touched_is_not_remembered(domino_looks):
    """The arm moved a domino since the look: what hides the old place says nothing about where it is now."""
    whole, hidden = domino_looks["whole"], domino_looks["hidden"]
    assert "domino" not in fuse(whole, hidden, touched={"domino"}).objects


def test_convex_polygons_intersect_counter_clockwise():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 0.1 + 0.5
    shifted = square + 0.05
    overlap = intersect_convex(square, shifted)
    assert polygon_area(overlap) == pytest.approx(0.0025, rel=1e-4)
    assert len(intersect_convex(square, square + 0.5)) == 0


def test_footprints_that_share_vertices_and_an_edge_intersect():
    """Two looks' outlines agree where both frames saw the object: the same vertices, the same edge. Their overlap
    is still found, and it is the smaller outline when one holds the other."""
    hexagon = np.array([[0.0, 0.0], [0.04, -0.01], [0.08, 0.0], [0.09, 0.04], [0.05, 0.07], [0.0, 0.05]]) + 0.6
    grown = np.vstack([hexagon[:3], np.array([[0.10, 0.05], [0.05, 0.10], [-0.01, 0.06]]) + 0.6])  # behind an occluder
    assert polygon_area(grown) > polygon_area(hexagon)
    overlap = intersect_convex(hexagon, grown)
    assert polygon_area(overlap) == pytest.approx(polygon_area(hexagon), rel=1e-9)
    assert polygon_area(intersect_convex(grown[::-1], hexagon)) == pytest.approx(polygon_area(hexagon), rel=1e-9)

