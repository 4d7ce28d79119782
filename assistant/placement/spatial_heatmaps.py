"""Spatial-RelNet as a heatmap provider: the learned maps the robot samples its placement from.

The network sees only what a real robot would: the camera image and the reference's box (from the
segmentation-derived detections); it knows nothing of the 3-D scene. Loaded weights are cached
per process and path, so a study replay of hundreds of trials loads them once.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from assistant.perception.boxes import Box
from assistant.placement.heatmaps import Heatmaps
from assistant.scene.camera import Observation


@lru_cache(maxsize=4)
def _load(path: str | None):
    from assistant.models.spatial_weights import load_spatial_relnet

    return load_spatial_relnet(Path(path) if path else None)


class SpatialRelNetHeatmaps:
    """Six maps from the trained Spatial-RelNet (default: the weights shipped with the package)."""

    name = "spatial-relnet"

    def __init__(self, weights: Path | None = None) -> None:
        self.model, self.meta = _load(str(weights) if weights else None)

    def predict(self, observation: Observation, reference: str, reference_box: Box) -> Heatmaps:
        from assistant.models.spatial_relnet import predict_maps

        return Heatmaps(predict_maps(self.model, observation.rgb, reference_box), self.name)
