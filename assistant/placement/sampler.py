"""From a relation's heatmap to candidate 3-D targets the arm can reach and the object fits on.

The heatmap says where the relation would hold; the placement mask says where the held object
can physically go: on a free support surface (the table, or the reference's top / interior for
on top / inside), with its whole footprint clear of other objects (and, for on top / inside, well
inside the reference's outline: the paper's robot failed on borders of small references), and
within the arm's reach. Candidates are drawn from heatmap x mask and handed back best-first (most
likely first), so the caller tries the clearest drawn spot first and falls back to the next when
IK or planning fails.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from assistant.errors import AssistantError
from assistant.perception.polygons import points_in_polygon_by
from assistant.perception.scene_model import PerceivedScene
from assistant.relation import Relation
from assistant.scene.geometry import signed_distance_to_polygon
from assistant.placement.settings import NEAR_SCALE, SamplerSettings
from assistant.scene.relations import OracleConfig

Reachability = Callable[[np.ndarray], np.ndarray]
"""Maps world points (N, 3) to a boolean array (N,): can the arm place there?"""


class NoPlacementError(AssistantError):
    """No pixel is both likely for the relation and physically possible; the message says which part failed."""

    exit_code = 9


@dataclass(frozen=True)
class PlacementMask:
    """Why each pixel is or is not a possible place (all boolean (H, W))."""

    surface: np.ndarray
    clear: np.ndarray
    reachable: np.ndarray

    @property
    def allowed(self) -> np.ndarray:
        return self.surface & self.clear & self.reachable


@dataclass(frozen=True)
class PlacementCandidate:
    """One drawn target: its pixel, the 3-D point where the object's bottom goes, and its probability."""

    pixel: tuple[int, int]
    point: tuple[float, float, float]
    probability: float


def placement_mask(
    scene: PerceivedScene,
    reference: str,
    relation: Relation,
    held_radius: float,
    reachable: Reachability | None = None,
    clearance: float = 0.01,
    held: str | None = None,
) -> tuple[PlacementMask, np.ndarray]:
    """The placement mask and the world point (H, W, 3) under every pixel (`held` is no obstacle).

    Everything comes from the `PerceivedScene` (the camera's model, or the oracle's exact
    geometry when asked for as an upper bound): the free table surface; for on top the
    reference's seen top and for inside the interior seen through its opening (the held
    object's centre at least 0.6 of its radius inside their outline: the paper's robot failed on
    the borders of small references); the clearance from every other object's conservative
    footprint.
    """
    points = scene.points
    shape = points.shape[:2]
    target = scene.require(reference)
    stacked = relation in (Relation.ON_TOP, Relation.INSIDE)
    surface = np.zeros(shape[0] * shape[1], bool)
    outline = None
    if relation is Relation.INSIDE and target.interior is not None:
        surface[target.interior.pixels] = True
        outline = target.interior.opening
    elif stacked:
        surface[target.top_pixels] = True
        outline = target.top
    else:
        surface[:] = scene.table_pixels.reshape(-1)
    surface &= np.isfinite(points.reshape(-1, 3)).all(axis=1)

    flat = points.reshape(-1, 3)[:, :2]
    clear = np.ones(surface.size, bool)
    candidates = np.flatnonzero(surface)
    if outline is not None:
        clear[candidates] &= points_in_polygon_by(flat[candidates], outline) >= held_radius * 0.6
    keep_off = held_radius + clearance
    for obstacle in scene.obstacles(exclude=[name for name in (held, reference if stacked else None) if name]):
        low, high = obstacle.footprint.min(axis=0) - keep_off, obstacle.footprint.max(axis=0) + keep_off
        xy = flat[candidates]
        near = np.flatnonzero(((xy >= low) & (xy <= high)).all(axis=1))
        if len(near):
            distance = signed_distance_to_polygon(xy[near], obstacle.footprint)
            clear[candidates[near]] &= distance >= keep_off
    surface, clear = surface.reshape(shape), clear.reshape(shape)

    reach = np.ones(shape, bool)
    if reachable is not None:
        possible = surface & clear
        reach[:] = False
        if possible.any():
            reach[possible] = reachable(points[possible])
    return PlacementMask(surface, clear, reach), points


def sample_candidates(
    heatmap: np.ndarray,
    mask: PlacementMask,
    points: np.ndarray,
    rng: np.random.Generator,
    count: int = 10,
    sharpness: float = 1.0,
    near: tuple[float, float] | None = None,
    near_scale: float = NEAR_SCALE,
    within: np.ndarray | None = None,
    best_first: bool = True,
) -> list[PlacementCandidate]:
    """Up to `count` distinct pixels drawn in proportion to (heatmap x mask) ** sharpness, most likely first.

    Drawing keeps the fallbacks spread over the map (if the best spot is unreachable, the next
    one tried is not its neighbour by construction); ordering the draws best-first makes the arm
    try the clearest of them first (`assistant eval sampling` compares both orders; docs/run.md).

    `sharpness` > 1 favours the map's clearest spots over its wide tails (the far end of "left"
    covers more pixels than the spot next to the reference, so plain sampling lands far too often).
    `near` (the reference's centre on the table, world x, y) multiplies the weight by
    exp(-distance / near_scale): "right of the box" means beside it, which a learned map cannot
    say: RelNet only ever saw pairs that formed a relation (all within 35 cm), never a far pair
    labelled "none", so its "right" carries on to the image border.
    `within` (boolean, the image's shape) keeps only those pixels, e.g. `beside_reference`.
    `best_first=False` keeps the draw order (the comparison of `assistant eval sampling`).
    """
    allowed = mask.allowed if within is None else mask.allowed & within
    allowed = allowed & np.isfinite(points).all(axis=-1)  # a pixel without depth cannot be lifted to a target
    weight = np.where(allowed, np.clip(heatmap, 0.0, None), 0.0) ** sharpness
    if near is not None:
        distance = np.hypot(points[..., 0] - near[0], points[..., 1] - near[1])
        weight = weight * np.exp(-np.nan_to_num(distance, nan=np.inf) / near_scale)
    weight = weight.reshape(-1)
    total = float(weight.sum())
    if total <= 0:
        if within is not None and (np.where(mask.allowed, heatmap, 0.0) > 0).any():
            raise NoPlacementError("every free, reachable spot the map supports is too far from the reference "
                                   "for the relation")
        raise NoPlacementError(explain_empty(heatmap, mask))
    nonzero = int((weight > 0).sum())
    chosen = rng.choice(weight.size, size=min(count, nonzero), replace=False, p=weight / total)
    height, width = heatmap.shape
    candidates = []
    for index in chosen:
        v, u = divmod(int(index), width)
        x, y, z = points[v, u]
        candidates.append(PlacementCandidate((u, v), (float(x), float(y), float(z)), float(weight[index] / total)))
    return sorted(candidates, key=lambda c: -c.probability) if best_first else candidates


def held_radius(extents: tuple[float, float, float]) -> float:
    """Half the held object's larger horizontal extent (the robot knows what it holds): the clearance it needs."""
    return 0.5 * max(extents[0], extents[1])


def draw_placements(scene: PerceivedScene, heatmap: np.ndarray, reference: str, relation: Relation, radius: float,
                    held: str, reachable: Reachability | None, rng: np.random.Generator,
                    settings: SamplerSettings = SamplerSettings()) -> tuple[list[PlacementCandidate], PlacementMask]:
    """Candidates for placing the held object (`radius`: `held_radius`) in `relation` to `reference`, and their mask.

    The reference's position, and so the reach of the words, comes from the scene model's points
    of it (`SeenFootprint`: what the camera saw, not the conservative footprint), as it would on
    a real robot.
    """
    mask, points = placement_mask(scene, reference, relation, radius, reachable=reachable, held=held)
    near = within = None
    if settings.near_scale is not None:
        seen = scene.require(reference).points
        footprint = SeenFootprint.of(seen)
        near = footprint.center if footprint is not None else None
        if relation not in (Relation.INSIDE, Relation.ON_TOP):
            within = beside_reference(points, seen, OracleConfig().far_gap, radius)
    candidates = sample_candidates(heatmap, mask, points, rng, count=settings.count, sharpness=settings.sharpness,
                                   near=near, near_scale=settings.near_scale or NEAR_SCALE, within=within,
                                   best_first=settings.best_first)
    return candidates, mask


@dataclass(frozen=True)
class SeenFootprint:
    """The reference's footprint on the table plane as the depth camera sees it (no scene knowledge)."""

    center: tuple[float, float]
    size: tuple[float, float]
    angle_degrees: float

    @staticmethod
    def of(reference_points: np.ndarray) -> SeenFootprint | None:
        """The oriented rectangle around the reference's visible points (`cv2.minAreaRect`), None if under 3.

        Its centre, not the points' median, is where "on top" and "inside" are best: an oblique
        camera sees a box's front face too, which pulls the median towards the camera (docs/run.md
        has the "on top" ratings of both).
        """
        if len(reference_points) < 3:
            return None
        (cx, cy), (w, h), angle = cv2.minAreaRect(np.asarray(reference_points)[:, :2].astype(np.float32))
        return SeenFootprint((float(cx), float(cy)), (float(w), float(h)), float(angle))

    def gap(self, points: np.ndarray) -> np.ndarray:
        """Distance on the table plane from each point (..., 3) to the rectangle (0 inside; inf for NaN)."""
        c, s = np.cos(np.radians(self.angle_degrees)), np.sin(np.radians(self.angle_degrees))
        dx, dy = points[..., 0] - self.center[0], points[..., 1] - self.center[1]
        local_x, local_y = c * dx + s * dy, -s * dx + c * dy
        gap = np.hypot(np.maximum(np.abs(local_x) - self.size[0] / 2, 0.0),
                       np.maximum(np.abs(local_y) - self.size[1] / 2, 0.0))
        return np.nan_to_num(gap, nan=np.inf)


def beside_reference(points: np.ndarray, reference_points: np.ndarray, max_gap: float, held_radius: float) -> np.ndarray:
    """Pixels whose point lies within `max_gap` (minus the held object's radius) of the reference.

    The reference's footprint is its `SeenFootprint` (depth + segmentation, no scene knowledge).
    Spatial words have a reach (`OracleConfig.far_gap`: farther apart, nothing is "left of"
    anything), which the learned maps do not know (see `sample_candidates`).
    """
    footprint = SeenFootprint.of(reference_points)
    if footprint is None:
        return np.ones(points.shape[:2], bool)
    return footprint.gap(points) + held_radius < max_gap


def explain_empty(heatmap: np.ndarray, mask: PlacementMask) -> str:
    """Which requirement left no pixel: the relation's map, free surface, the footprint, or reach."""
    likely = heatmap > 0
    if not likely.any():
        return "the heatmap gives this relation no support anywhere in the image"
    if not (likely & mask.surface).any():
        return "no free surface where the relation would hold (the spot is covered by other objects)"
    if not (likely & mask.surface & mask.clear).any():
        return "the held object does not fit anywhere the relation would hold (too little free space)"
    return "every spot where the relation would hold is out of the arm's reach"
