"""Heatmap providers: where placing the subject would form each relation, per pixel.

Providers stand behind one interface: the oracle's dense map (an upper bound), Spatial-RelNet
(`spatial_heatmaps`), and a flat map (`UniformHeatmaps`): the same sampler and masks with no
knowledge of the relation, to measure what a map adds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from assistant.dataset.ground_truth import placement_region
from assistant.perception.boxes import Box
from assistant.relation import Relation
from assistant.scene.camera import Observation
from assistant.scene.relations import ViewerFrame, clarity
from assistant.scene.world import World


@dataclass(frozen=True)
class Heatmaps:
    """Six per-pixel placement maps in [0, 1], channel order of `Relation`."""

    maps: np.ndarray
    """float32 (6, H, W)."""
    source: str

    def of(self, relation: Relation) -> np.ndarray:
        return self.maps[relation.channel]


class HeatmapProvider(Protocol):
    """Anything that turns a camera frame and a reference into six placement maps."""

    name: str

    def predict(self, observation: Observation, reference: str, reference_box: Box) -> Heatmaps: ...


class OracleHeatmaps:
    """The relation oracle evaluated at every free-surface pixel (knows the true 3-D scene).

    A pixel's value is how clearly the relation would hold for a small subject set down there,
    rescaled from the oracle's (0.5, 1] to (0, 1]; where the relation would not hold it is 0.
    """

    name = "oracle"

    def __init__(self, world: World) -> None:
        self.world = world

    def predict(self, observation: Observation, reference: str, reference_box: Box) -> Heatmaps:
        viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
        scores = placement_region(observation, self.world.geometry(reference), self.world.objects[reference].body,
                                  self.world.table, viewer)
        return Heatmaps(clarity(scores), self.name)


class UniformHeatmaps:
    """A flat map: 1 at every pixel of every relation.

    Sampling from it leaves only what the sampler adds on its own: the placement mask (free
    surface, footprint, reach), the nearness weight and the reach of the words (`SamplerSettings`).
    """

    name = "uniform"

    def predict(self, observation: Observation, reference: str, reference_box: Box) -> Heatmaps:
        height, width = observation.rgb.shape[:2]
        return Heatmaps(np.ones((len(Relation), height, width), np.float32), self.name)
