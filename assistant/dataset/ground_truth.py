"""Ground-truth placement distributions for the test split, made the way the paper made them.

The paper asked three people to "spray" points where placing an item would reproduce a
relation and convolved the points with a fixed kernel. Here:

1. `placement_region`: the oracle is evaluated at every pixel lifted to 3-D with the depth
   image, for a small hypothetical subject (`placement_scores`). Only free surfaces count:
   pixels showing the table or the reference itself (its top, its interior); pixels on other
   objects score 0.
2. Three synthetic annotators (`ANNOTATORS`) spray strokes into the region where the relation
   holds (score > 0.5). Each has its own bias: how strongly it prefers the clearest spots
   (sampling weight (score - 0.5)^sharpness), how close to the reference it likes to stay
   (weight exp(-distance / reach), in pixels of the box size), and how wide its strokes are.
3. `distribution_from_points`: the sprayed points are convolved with a fixed Gaussian kernel
   (sigma `KERNEL_SIGMA_PX`) and normalised to sum to 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from assistant.perception.projection import depth_image_to_world
from assistant.relation import Relation
from assistant.scene.camera import Observation
from assistant.scene.depth_sensor import valid_depth
from assistant.scene.geometry import ObjectGeometry
from assistant.scene.relations import OracleConfig, ViewerFrame, clarity, placement_scores

KERNEL_SIGMA_PX = 6.0
"""Width of the fixed kernel that turns sprayed points into a dense distribution (320x240 images)."""


@dataclass(frozen=True)
class Annotator:
    """A synthetic annotator's habits."""

    name: str
    sharpness: float
    """Exponent on (score - 0.5): high values spray only where the relation is clearest."""
    reach: float | None
    """Preferred distance from the reference box, in box half-diagonals (None: no preference)."""
    strokes: int
    points_per_stroke: int
    stroke_radius_px: float


ANNOTATORS: tuple[Annotator, ...] = (
    Annotator("careful", sharpness=3.0, reach=1.5, strokes=6, points_per_stroke=15, stroke_radius_px=4.0),
    Annotator("casual", sharpness=1.0, reach=None, strokes=10, points_per_stroke=12, stroke_radius_px=8.0),
    Annotator("close", sharpness=1.5, reach=0.8, strokes=8, points_per_stroke=12, stroke_radius_px=5.0),
)


def placement_region(
    observation: Observation,
    reference: ObjectGeometry,
    reference_body: int,
    table_body: int,
    viewer: ViewerFrame,
    config: OracleConfig = OracleConfig(),
) -> np.ndarray:
    """Oracle scores (6, H, W) for setting a small subject down on each visible free-surface pixel."""
    points = depth_image_to_world(observation.depth, observation.intrinsics, observation.world_T_camera)
    free = (observation.segmentation == table_body) | (observation.segmentation == reference_body)
    free &= valid_depth(observation.depth)  # pixels without depth (a noisy sensor's holes) score 0
    scores = np.zeros((len(Relation),) + observation.depth.shape, np.float32)
    if free.any():
        scores[:, free] = placement_scores(points[free], reference, viewer, config=config)
    return scores


def clarity_on_grid(scores: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """(6, Hf, Wf): the clarity of oracle scores (6, H, W) averaged over each cell of a (Hf, Wf) grid.

    What a perfect graded RelNet would say on its stride-8 grid (`training/oracle_fields.py`).
    """
    hf, wf = grid
    return np.stack([cv2.resize(channel, (wf, hf), interpolation=cv2.INTER_AREA) for channel in clarity(scores)])


def spray(scores: np.ndarray, annotator: Annotator, reference_center: tuple[float, float],
          reference_scale: float, rng: np.random.Generator) -> np.ndarray:
    """Points (N, 2) as (u, v) that one annotator sprays into the region where `scores` > 0.5."""
    height, width = scores.shape
    region = scores > 0.5
    if not region.any():
        return np.zeros((0, 2), np.int16)
    v, u = np.nonzero(region)
    weight = (scores[v, u] - 0.5 + 1e-3) ** annotator.sharpness
    if annotator.reach is not None:
        distance = np.hypot(u - reference_center[0], v - reference_center[1]) / max(reference_scale, 1.0)
        weight = weight * np.exp(-distance / annotator.reach)
    weight = weight / weight.sum()
    centres = rng.choice(len(u), size=annotator.strokes, p=weight)
    points = []
    for centre in centres:
        offsets = rng.normal(0.0, annotator.stroke_radius_px, size=(annotator.points_per_stroke, 2))
        candidates = np.round(np.array([u[centre], v[centre]]) + offsets).astype(int)
        inside = (candidates[:, 0] >= 0) & (candidates[:, 0] < width) & (candidates[:, 1] >= 0) & (candidates[:, 1] < height)
        candidates = candidates[inside]
        # a spray lands only where the annotator sees the relation hold
        candidates = candidates[region[candidates[:, 1], candidates[:, 0]]]
        points.append(candidates)
    return np.concatenate(points).astype(np.int16) if points else np.zeros((0, 2), np.int16)


def distribution_from_points(points: np.ndarray, height: int, width: int, sigma: float = KERNEL_SIGMA_PX) -> np.ndarray:
    """Sprayed points convolved with the fixed Gaussian kernel, normalised to sum 1 (zeros if none)."""
    canvas = np.zeros((height, width), np.float32)
    if len(points):
        np.add.at(canvas, (points[:, 1].astype(int), points[:, 0].astype(int)), 1.0)
        canvas = cv2.GaussianBlur(canvas, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_CONSTANT)
    total = float(canvas.sum())
    return canvas / total if total > 0 else canvas


@dataclass(frozen=True)
class ImageGroundTruth:
    """All ground truth of one test image: per reference and relation, region scores and sprayed points."""

    references: tuple[str, ...]
    scores: np.ndarray
    """uint8 (R, 6, H, W): oracle score x 255 per pixel."""
    points: np.ndarray
    """int16 (M, 2): sprayed (u, v) points."""
    point_owner: np.ndarray
    """int16 (M, 3): (reference slot, relation channel, annotator index) of each point."""

    def region(self, reference: str, relation: Relation) -> np.ndarray:
        """Boolean (H, W): where the relation holds for this reference (score > 0.5)."""
        return self.scores[self.references.index(reference), relation.channel] > 127

    def annotator_points(self, reference: str, relation: Relation, annotator: int | None = None) -> np.ndarray:
        slot = self.references.index(reference)
        keep = (self.point_owner[:, 0] == slot) & (self.point_owner[:, 1] == relation.channel)
        if annotator is not None:
            keep &= self.point_owner[:, 2] == annotator
        return self.points[keep]

    def distribution(self, reference: str, relation: Relation, annotator: int | None = None) -> np.ndarray:
        """The dense ground-truth distribution (all annotators pooled, or one of them)."""
        _, _, height, width = self.scores.shape
        return distribution_from_points(self.annotator_points(reference, relation, annotator), height, width)

    def save(self, path) -> None:
        from assistant.outputs import write_npz_atomic

        write_npz_atomic(path, compressed=True, references=np.array(self.references), scores=self.scores,
                         points=self.points, point_owner=self.point_owner)

    @staticmethod
    def load(path) -> "ImageGroundTruth":
        with np.load(path) as data:
            return ImageGroundTruth(tuple(str(r) for r in data["references"]), data["scores"], data["points"], data["point_owner"])


def respray(truth: ImageGroundTruth, reference: str, centre: tuple[float, float], scale: float,
            rng: np.random.Generator) -> np.ndarray:
    """float32 (6, H, W): the three annotators asked once more, from the stored oracle scores.

    Each relation's pooled distribution as `annotate_image` would have made it with other dice:
    how well a second sitting of the same annotators agrees with the first is the most any map
    can be expected to agree with the ground truth (the annotators' own test-retest spread).
    """
    slot = truth.references.index(reference)
    _, _, height, width = truth.scores.shape
    maps = np.zeros((len(Relation), height, width), np.float32)
    for relation in Relation:
        region = truth.scores[slot, relation.channel].astype(np.float32) / 255.0
        points = [spray(region, annotator, centre, scale, rng) for annotator in ANNOTATORS]
        maps[relation.channel] = distribution_from_points(np.concatenate(points), height, width)
    return maps


def annotate_image(
    observation: Observation,
    references: dict[str, tuple[ObjectGeometry, int, tuple[float, float], float]],
    table_body: int,
    viewer: ViewerFrame,
    rng: np.random.Generator,
) -> ImageGroundTruth:
    """Ground truth for every visible reference: `references[name] = (geometry, body, box centre, box half-diagonal)`."""
    names = tuple(references)
    height, width = observation.depth.shape
    scores = np.zeros((len(names), len(Relation), height, width), np.uint8)
    points, owners = [], []
    for slot, name in enumerate(names):
        geometry, body, centre, scale = references[name]
        region = placement_region(observation, geometry, body, table_body, viewer)
        scores[slot] = np.round(np.clip(region, 0, 1) * 255).astype(np.uint8)
        for relation in Relation:
            for index, annotator in enumerate(ANNOTATORS):
                sprayed = spray(region[relation.channel], annotator, centre, scale, rng)
                points.append(sprayed)
                owners.append(np.tile(np.array([slot, relation.channel, index], np.int16), (len(sprayed), 1)))
    all_points = np.concatenate(points) if points else np.zeros((0, 2), np.int16)
    all_owners = np.concatenate(owners) if owners else np.zeros((0, 3), np.int16)
    return ImageGroundTruth(names, scores, all_points.astype(np.int16), all_owners.astype(np.int16))
