"""The shipped Spatial-RelNet weights: they load, and their maps point the right way on the default scene.

The default scene (`assistant run` without --scene) is rendered as `assistant run` renders it; for
each relation the mode of the predicted map must lie where the relation puts it relative to the
reference's box: left of it, right of it, below it in the image (in front, nearer the camera),
above it (behind), and within the box for inside (the bowl) and on top (the box).
"""

from __future__ import annotations

import numpy as np
import pytest

from assistant.models.spatial_relnet import predict_maps
from assistant.models.spatial_weights import SHIPPED_WEIGHTS, load_spatial_relnet
from assistant.perception.boxes import boxes_from_segmentation
from assistant.pipeline.run import default_scene
from assistant.relation import Relation


@pytest.fixture(scope="module")
def default_view():
    spec = default_scene()
    world = spec.build()
    try:
        observation = world.render(spec.viewpoint)
        bodies = {name: handle.body for name, handle in world.objects.items()}
        boxes = {name: found[0] for name, found in boxes_from_segmentation(observation.segmentation, bodies).items()}
    finally:
        world.close()
    return observation.rgb, boxes


def test_the_shipped_weights_exist_and_load():
    model, meta = load_spatial_relnet()
    assert SHIPPED_WEIGHTS.stat().st_size < 5_000_000, "shipped weights must stay small"
    assert meta["step"] > 0 and meta["train"]["loss"] == "sampled"
    assert (SHIPPED_WEIGHTS.parent / "MODEL_CARD.md").exists()


def _mode(heatmap: np.ndarray) -> tuple[int, int]:
    v, u = np.unravel_index(int(np.argmax(heatmap)), heatmap.shape)
    return int(u), int(v)


@pytest.mark.slow
@pytest.mark.parametrize(("relation", "reference"), [
    (Relation.LEFT, "box"), (Relation.RIGHT, "box"), (Relation.IN_FRONT, "box"), (Relation.BEHIND, "box"),
    (Relation.ON_TOP, "box"), (Relation.INSIDE, "bowl"),
])
def test_modes_lie_where_each_relation_puts_them(default_view, relation, reference):
    rgb, boxes = default_view
    model, _ = load_spatial_relnet()
    box = boxes[reference]
    maps = predict_maps(model, rgb, box)
    assert maps.shape == (6,) + rgb.shape[:2] and 0.0 <= maps.min() and maps.max() <= 1.0
    u, v = _mode(maps[relation.channel])
    cu, cv = box.center
    if relation is Relation.LEFT:
        assert u < box.u0, (u, box)
    elif relation is Relation.RIGHT:
        assert u >= box.u1, (u, box)
    elif relation is Relation.IN_FRONT:
        assert v > cv, (v, box)
    elif relation is Relation.BEHIND:
        assert v < cv, (v, box)
    else:
        assert box.u0 <= u < box.u1 and box.v0 <= v < box.v1, ((u, v), box)
