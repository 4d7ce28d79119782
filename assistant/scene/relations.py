"""The relation oracle: the one geometric definition of the six relations.

Everything that needs to know whether "the mug is left of the box" asks this module: the
dataset labels, the ground-truth placement maps, the oracle heatmaps, the study's rater.

Definitions (subject S, reference R; all thresholds live in `OracleConfig`):

* Viewer frame. "left/right" are as seen through the camera and "in front" is closer to the
  camera, so directions live in a table-plane frame built from the camera pose: `forward` is the
  table-plane direction that points away from the viewer (the sum of the projected viewing
  direction and the projected image-up direction, which stays well defined from oblique to
  straight top-down views), `right = forward x z`.
* inside: R has an interior (a container); S's footprint centre lies in R's interior outline;
  S's bottom is below R's rim and not below R's bottom.
* on_top: S's bottom is within `vertical_tolerance` of R's top and S's footprint centre lies
  in R's footprint; only if S is not inside R (inside takes precedence).
* left / right / behind / in_front: neither of the above; S and R overlap in height by more than
  `vertical_tolerance` or, for thin objects, half the thinner one's height (they stand side by
  side, so S stacked on R or R on S forms no direction); S's centre is outside R's
  footprint; the gap between their footprints is below `far_gap`; and the direction from R's
  footprint centre to S's, in the viewer frame, is within 45 degrees of the relation's axis
  (right = 0, behind = 90, left = 180, in_front = -90 degrees). Each direction owns a 90-degree
  sector, so at most one holds and exactly at a 45-degree boundary neither does.

Scores are graded in [0, 1] and a relation holds exactly when its score is above 0.5:
* inside / on_top: 0.5 + 0.5 * centrality, centrality = depth of S's centre inside the outline
  divided by the outline's inner radius (1 at the middle, 0 at the border).
* directions: 0.5 + 0.5 * (1 - angle / 45 deg) * proximity, proximity = 1 up to `near_gap`,
  falling linearly to 0 at `far_gap`. When a direction does not hold, its score falls from 0.5
  at the sector boundary to 0 at 90 degrees off-axis (and with the gap beyond `far_gap`), so the
  score is continuous across the boundary between neighbouring relations.

The core works on arrays, so the same definition labels real objects (`judge`) and evaluates
a hypothetical subject at every pixel of an image (`placement_scores`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assistant.relation import DIRECTIONAL, Relation
from assistant.scene.geometry import ObjectGeometry, polygon_centroid, polygon_gap, signed_distance_to_polygon

_AXIS_DEGREES = {Relation.RIGHT: 0.0, Relation.BEHIND: 90.0, Relation.LEFT: 180.0, Relation.IN_FRONT: -90.0}


@dataclass(frozen=True)
class OracleConfig:
    """Thresholds of the geometric definitions (metres)."""

    near_gap: float = 0.10
    """Up to this gap between footprints a direction is fully clear."""
    far_gap: float = 0.35
    """From this gap on, two objects are too far apart to be "left of" each other."""
    vertical_tolerance: float = 0.02
    """How far S's bottom may be from R's top and still rest "on top"."""
    rim_margin: float = 0.005
    """S's bottom must be this far below R's rim to count as inside."""


@dataclass(frozen=True)
class ViewerFrame:
    """Table-plane directions of the viewer: unit `right` and `forward` (away from the camera)."""

    right: np.ndarray
    forward: np.ndarray

    @staticmethod
    def from_camera_pose(world_T_camera: np.ndarray) -> "ViewerFrame":
        """From a camera pose in the OpenCV convention (x right, y down, z along the view)."""
        rotation = np.asarray(world_T_camera, float)[:3, :3]
        view = rotation[:, 2]
        image_up = -rotation[:, 1]
        forward = view[:2] + image_up[:2]
        norm = float(np.linalg.norm(forward))
        if norm < 1e-9:
            raise ValueError("camera looks along the table plane's normal with no defined up direction")
        forward = forward / norm
        right = np.array([forward[1], -forward[0]])
        return ViewerFrame(right=right, forward=forward)

    @staticmethod
    def facing(forward_xy: tuple[float, float]) -> "ViewerFrame":
        """A viewer looking along `forward_xy` in the table plane (handy for tests)."""
        f = np.asarray(forward_xy, float)
        f = f / np.linalg.norm(f)
        return ViewerFrame(right=np.array([f[1], -f[0]]), forward=f)


@dataclass(frozen=True)
class RelationJudgement:
    """The oracle's verdict for one (subject, reference) pair."""

    subject: str
    reference: str
    scores: dict[Relation, float]

    @property
    def holding(self) -> tuple[Relation, ...]:
        """Relations that hold (score above 0.5), in the enum's order."""
        return tuple(r for r in Relation if self.scores[r] > 0.5)

    def holds(self, relation: Relation) -> bool:
        return self.scores[relation] > 0.5

    def to_json(self) -> dict:
        return {
            "subject": self.subject,
            "reference": self.reference,
            "relations": [r.value for r in self.holding],
            "scores": {r.value: round(float(self.scores[r]), 4) for r in Relation},
        }


def judge(
    subject: ObjectGeometry,
    reference: ObjectGeometry,
    viewer: ViewerFrame,
    config: OracleConfig = OracleConfig(),
) -> RelationJudgement:
    """Which relations the subject forms with the reference, with graded scores."""
    gap = polygon_gap(subject.footprint(), reference.footprint())
    scores = _relation_scores(
        center_xy=subject.footprint_center()[None, :],
        z_min=np.array([subject.z_min]),
        z_max=np.array([subject.z_max]),
        gap=np.array([gap]),
        reference=reference,
        viewer=viewer,
        config=config,
    )[:, 0]
    return RelationJudgement(subject.name, reference.name, {r: float(scores[r.channel]) for r in Relation})


def clarity(scores: np.ndarray) -> np.ndarray:
    """How clearly a relation holds, from its score: 0 at or below 0.5 (does not hold), 1 at 1.

    The oracle region's map, the oracle heatmaps and a graded RelNet's targets all use this.
    """
    return np.clip((np.asarray(scores, dtype=np.float32) - 0.5) * 2.0, 0.0, 1.0)


def placement_scores(
    points: np.ndarray,
    reference: ObjectGeometry,
    viewer: ViewerFrame,
    subject_radius: float = 0.03,
    subject_height: float = 0.05,
    config: OracleConfig = OracleConfig(),
) -> np.ndarray:
    """Scores (6, ...) for a small subject set down with its bottom centre at each 3-D point.

    The hypothetical subject is a cylinder of `subject_radius` and `subject_height`; `points`
    has shape (..., 3), e.g. every pixel of a depth image lifted to the world.
    """
    pts = np.asarray(points, float)
    flat = pts.reshape(-1, 3)
    distance = signed_distance_to_polygon(flat[:, :2], reference.footprint())
    gap = np.maximum(distance - subject_radius, 0.0)
    scores = _relation_scores(
        center_xy=flat[:, :2],
        z_min=flat[:, 2],
        z_max=flat[:, 2] + subject_height,
        gap=gap,
        reference=reference,
        viewer=viewer,
        config=config,
    )
    return scores.reshape((len(Relation),) + pts.shape[:-1])


def _centrality(points_xy: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Depth inside a convex outline relative to its inner radius: 1 at the middle, <= 0 outside."""
    distance = signed_distance_to_polygon(points_xy, outline)
    inner_radius = max(-float(signed_distance_to_polygon(polygon_centroid(outline)[None], outline)[0]), 1e-6)
    return np.clip(-distance / inner_radius, -np.inf, 1.0)


def _relation_scores(
    *,
    center_xy: np.ndarray,
    z_min: np.ndarray,
    z_max: np.ndarray,
    gap: np.ndarray,
    reference: ObjectGeometry,
    viewer: ViewerFrame,
    config: OracleConfig,
) -> np.ndarray:
    """The definitions of the module docstring, on N subjects at once; returns (6, N)."""
    n = center_xy.shape[0]
    scores = np.zeros((len(Relation), n))
    ref_top, ref_bottom = reference.z_max, reference.z_min

    # inside
    inside = np.zeros(n, bool)
    if reference.interior is not None:
        c_in = _centrality(center_xy, reference.interior.footprint())
        inside = (c_in > 0) & (z_min < ref_top - config.rim_margin) & (z_min >= ref_bottom - config.vertical_tolerance)
        scores[Relation.INSIDE.channel] = np.where(inside, 0.5 + 0.5 * np.clip(c_in, 0, 1), 0.25 * np.clip(c_in, 0, 1) * (z_min < ref_top + config.vertical_tolerance))

    # on top
    c_top = _centrality(center_xy, reference.footprint())
    dz = np.abs(z_min - ref_top)
    resting = dz <= config.vertical_tolerance
    on_top = resting & (c_top > 0) & ~inside
    near_height = np.clip(1.0 - (dz - config.vertical_tolerance) / config.vertical_tolerance, 0.0, 1.0)
    scores[Relation.ON_TOP.channel] = np.where(
        on_top, 0.5 + 0.5 * np.clip(c_top, 0, 1), 0.5 * np.clip(c_top, 0, 1) * near_height * ~inside
    )

    # directions
    offset = center_xy - reference.footprint_center()[None, :]
    x_v = offset @ viewer.right
    y_v = offset @ viewer.forward
    theta = np.degrees(np.arctan2(y_v, x_v))
    # the height overlap must exceed the tolerance, capped at half the thinner object's height so
    # that thin items (plate, tablet, domino) standing on the same table still count as side by side
    margin = np.minimum(config.vertical_tolerance, 0.5 * np.minimum(z_max - z_min, ref_top - ref_bottom))
    side_by_side = (z_min < ref_top - margin) & (ref_bottom < z_max - margin)
    eligible = side_by_side & ~inside & ~on_top & (c_top <= 0)
    proximity = np.clip(1.0 - (gap - config.near_gap) / (config.far_gap - config.near_gap), 0.0, 1.0)
    beyond = np.clip(1.0 - (gap - config.far_gap) / config.far_gap, 0.0, 1.0)
    for relation in DIRECTIONAL:
        delta = np.abs((theta - _AXIS_DEGREES[relation] + 180.0) % 360.0 - 180.0)
        holds = eligible & (delta < 45.0) & (gap < config.far_gap)
        held_score = 0.5 + 0.5 * (1.0 - delta / 45.0) * proximity
        near_miss = 0.5 * np.clip(1.0 - (delta - 45.0) / 45.0, 0.0, 1.0) * np.where(gap < config.far_gap, 1.0, beyond)
        scores[relation.channel] = np.where(holds, held_score, np.where(eligible, np.minimum(near_miss, 0.5), 0.0))
    return scores


def angle_in_viewer_frame(offset_xy: np.ndarray, viewer: ViewerFrame) -> float:
    """Direction of a table-plane offset as seen by the viewer, degrees (right = 0, behind = 90)."""
    return math.degrees(math.atan2(float(offset_xy @ viewer.forward), float(offset_xy @ viewer.right)))
