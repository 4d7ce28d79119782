"""The perceived scene: what the robot knows of the table from one RGB-D frame and its segmentation.

    scene = perceive(observation, labels={segment_id: "box", ...}, ignore=(robot_body,))
    box = scene.require("box")        # CannotSeeError ("I cannot see the box from here"), exit 8
    box.footprint, box.height, box.top, box.interior

The segmentation image stands in for an object detector: `labels` names each segment id, as a
detector's class labels would, and nothing else about the objects is read from the simulator.
`ignore` lists the segments of the robot's own body (a real robot filters itself out of its
depth image with its own model, as MoveIt's self filter does). The table is not a label: it is
found as the dominant, roughly horizontal plane of the unlabelled depth points (RANSAC).

Per object the model holds its 3-D points, its footprint on the table plane, its height above
the plane, its top surface and, for containers (a class property: the catalog says a bowl is
one), the interior seen through the opening. Depth pixels that are not finite or not positive
are missing (a noisy sensor's holes) and are left out everywhere.

Unseen parts are handled conservatively, in two directions, because the two uses err on
opposite sides:

- **Obstacles (footprint)** are over-approximated. The camera never sees an object's back; what
  is behind the visible surface could be object, down to the table, along the camera ray (its
  shadow). Each visible point is extended away from the camera by that shadow, capped at
  `PerceptionSettings.hidden_depth`, and the hull is dilated by `PerceptionSettings.margin`
  (pixel size, depth edges). The full shadow would make a 10 cm box seen at 35 degrees 14 cm
  deeper than it is; the cap bounds how deep an object may hide behind its visible outline.
  Measured against the true footprints in docs/perception.md.
- **Support (top, interior)** is under-approximated: the top is only where the top was seen;
  the interior only the rim's hull shrunk by `opening_margin` (a wall's thickness), and only
  interior pixels actually seen can be targets.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from assistant.errors import AssistantError
from assistant.perception.polygons import (
    convex_hull,
    dilate_polygon,
    points_in_polygon_by,
    polygon_area,
    shrink_polygon,
    simplify_convex,
)
from assistant.perception.projection import depth_image_to_world, pixels_to_world
from assistant.scene.camera import Observation
from assistant.scene.catalog import CATALOG
from assistant.scene.depth_sensor import valid_depth


class CannotSeeError(AssistantError):
    """An object the instruction needs is not in the camera's view, or too little of it shows to use."""

    exit_code = 8

    def __init__(self, name: str, detail: str = "") -> None:
        self.name = name
        super().__init__(f"I cannot see the {name} from here{detail}; move it, or the camera, so that it is in view")


SIMPLIFY_TOLERANCE = 0.001
"""Metres a footprint's outline may move inwards when its vertices are thinned (then added back)."""


@dataclass(frozen=True)
class PerceptionSettings:
    """Thresholds of `perceive` (metres unless named otherwise); each says what it guards against."""

    ransac_iterations: int = 64
    ransac_sample: int = 3000
    """Points scored per plane hypothesis (a random subset: the plane is found on it)."""
    refine_sample: int = 12000
    """Points the found plane is refined on by least squares (a random subset: averaging more adds nothing)."""
    ransac_threshold: float = 0.006
    """Inlier distance of the plane fit (a Kinect-like sensor's noise at 1 m is ~3 mm)."""
    max_tilt_degrees: float = 20.0
    """Plane hypotheses whose normal leans farther from world up are not the table."""
    seed: int = 0
    surface_tolerance: float = 0.012
    """A free pixel counts as table surface within this height of the plane."""
    top_band: float = 0.015
    """Points this close to an object's top height form its top surface."""
    hidden_depth: float = 0.03
    """Longest shadow behind a visible point that is counted as (possibly) object: see the module docstring."""
    occluded_depth: float = 0.05
    """How far an object may continue behind a nearer object (or past the image border) where its
    outline in the image ends against one."""
    occlusion_step: float = 0.01
    """A neighbour pixel at least this much nearer the camera occludes (metres of depth)."""
    margin: float = 0.004
    """Dilation of every footprint (one pixel at the table's distance, depth-edge pixels)."""
    opening_margin: float = 0.012
    """A container's opening is its rim's hull shrunk by this (the thickness of a wall)."""
    min_pixels: int = 30
    """An object whose mask (its segmentation pixels, with or without depth) is smaller is "occluded beyond use"."""
    min_depth_pixels: int = 8
    """An object with fewer pixels that have depth cannot be located in 3-D, however large its mask. Lower
    than `min_pixels` on purpose: a dark or shiny object keeps its mask (the detector sees it in the RGB)
    while the depth sensor loses most of it (a black domino keeps ~20 of ~80 pixels under Kinect noise)."""
    outlier_depth: float = 0.03
    """An object pixel whose depth lies farther than this from the median of its neighbours of the same object
    is left out: at a border, the sensor's lateral noise gives a pixel the depth of the surface beside or
    behind it (see `depth_outliers`)."""
    fill_radius: float = 3.0
    """Mask pixels without depth count for the footprint at the depth of the nearest pixel of the same object
    that has depth, if it is at most this many pixels away (a hole's surface is assumed to continue its
    neighbours'); farther ones stay out (see `filled_points`)."""
    max_depth: float = 3.5
    """Metres: depth beyond this is no measurement (a depth camera's range, the Kinect's 3.5 m). Where
    the renderer's rays hit nothing, the frame holds its far plane's depth (4 m): lifted as points,
    the band of them at the table's height would join the table and stretch its outline (and the
    planning scene's table slab) metres past the table, into a robot standing across it."""
    min_height: float = 0.004
    """Object points below this height above the plane are left out: at an object's edge a pixel can
    carry the table's depth behind it (a mixed pixel, a sensor's lateral noise)."""


@dataclass(frozen=True)
class TablePlane:
    """The table top: unit normal n (pointing up) and offset d, points x on it satisfy n . x = d."""

    normal: np.ndarray
    offset: float
    inliers: int
    """Refinement points within the RANSAC threshold of the plane (out of `refine_sample`)."""

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of world points (..., 3) above the plane."""
        return np.asarray(points) @ self.normal - self.offset

    def z_at(self, xy: np.ndarray) -> np.ndarray:
        """World z of the plane under (x, y) points (..., 2)."""
        xy = np.asarray(xy, float)
        return (self.offset - xy[..., 0] * self.normal[0] - xy[..., 1] * self.normal[1]) / self.normal[2]

    @property
    def tilt_degrees(self) -> float:
        return math.degrees(math.acos(float(np.clip(self.normal[2], -1.0, 1.0))))


@dataclass(frozen=True)
class PerceivedInterior:
    """A container's inside as seen through its opening."""

    opening: np.ndarray
    """(K, 2) CCW polygon: the rim's hull shrunk by a wall; a held object fits if its footprint is inside."""
    floor_z: float
    """World z of the lowest interior point seen (the floor, or the lowest inner wall point seen)."""
    rim_z: float
    pixels: np.ndarray
    """Flat image indices of the interior points seen (possible targets for "inside")."""


@dataclass(frozen=True)
class PerceivedObject:
    """One detected object: its points and the shapes derived from them (see the module docstring)."""

    name: str
    segment: int
    pixels: np.ndarray
    """Flat image indices of its valid depth pixels."""
    points: np.ndarray
    """(N, 3) world points of those pixels."""
    seen_footprint: np.ndarray
    """(K, 2) hull of the points projected on the table plane: only what was seen."""
    footprint: np.ndarray
    """(K, 2) conservative footprint: the seen one with the capped shadow and the margin."""
    height: float
    """Top above the table plane."""
    top: np.ndarray
    """(K, 2) hull of the top surface points (within `top_band` of the top)."""
    top_z: float
    top_pixels: np.ndarray
    """Flat image indices of the top surface points (possible targets for "on top")."""
    color: tuple[float, float, float]
    """Mean RGB (0-255) of its pixels."""
    interior: PerceivedInterior | None = None
    kind: str = ""
    """The detector's class (a catalog type) when `name` is an instance id ("mug_2"); empty: `name` is the type."""
    remembered: bool = False
    """Not detected in the newest frame, kept from an earlier look because that frame shows something nearer the
    camera where it was, not the table behind it (`perception.fusion`): hidden, not gone. Its pixels and points are
    the earlier frame's; it has no top pixels (nothing can be set on what is not seen)."""

    @property
    def type_name(self) -> str:
        """What kind of object it is (the detector's class): "mug" for "mug_2"."""
        return self.kind or self.name

    @property
    def pixel_count(self) -> int:
        return int(len(self.pixels))


@dataclass(frozen=True)
class PerceivedScene:
    """Everything the decision stages know of the scene (see the module docstring)."""

    plane: TablePlane
    objects: dict[str, PerceivedObject]
    points: np.ndarray
    """(H, W, 3) world point of every pixel (NaN where depth is missing)."""
    table_pixels: np.ndarray
    """(H, W) bool: free table surface (on the plane, not an object, not the robot)."""
    table_outline: np.ndarray
    """(K, 2) hull of the table surface seen."""
    camera_position: np.ndarray
    unusable: dict[str, int] = field(default_factory=dict)
    """Labelled objects too little of which is seen to use: name -> pixel count of its mask."""
    unusable_depth: dict[str, int] = field(default_factory=dict)
    """Of those, the ones whose mask is large enough but whose depth is (mostly) missing: name -> depth pixels."""
    source: str = "perceived"
    """"perceived" (from the frame) or "oracle" (the simulator's exact geometry: an upper bound)."""

    def require(self, name: str) -> PerceivedObject:
        """The object, or a CannotSeeError naming it (not in view, or too little of it seen)."""
        if name in self.objects:
            return self.objects[name]
        seen = self.unusable.get(name)
        detail = f" (only {seen} pixels of it are visible)" if seen else ""
        if name in self.unusable_depth:
            detail = (f" (its {seen} pixels show, but only {self.unusable_depth[name]} of them have depth: "
                      "a dark or shiny surface)")
        raise CannotSeeError(name, detail)

    def obstacles(self, exclude: Collection[str] = ()) -> list[PerceivedObject]:
        return [o for name, o in self.objects.items() if name not in exclude]


# -- the table plane ------------------------------------------------------------------------------
def fit_table_plane(points: np.ndarray, settings: PerceptionSettings = PerceptionSettings()) -> TablePlane:
    """RANSAC on (N, 3) world points, hypotheses scored on a seeded subset, refined by least squares.

    Only hypotheses whose normal is within `max_tilt_degrees` of world up count (the camera's
    pose is known, so "up" is), so a wall or an object's side is never taken for the table.
    """
    points = np.asarray(points, float)
    if len(points) < 3:
        raise CannotSeeError("table", " (no depth points)")
    rng = np.random.default_rng(settings.seed)
    sample = points[rng.choice(len(points), size=min(settings.ransac_sample, len(points)), replace=False)]
    triples = points[rng.integers(0, len(points), size=(settings.ransac_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-9
    normals = normals[usable] / lengths[usable, None]
    normals *= np.sign(normals[:, 2:3] + 1e-12)
    upright = normals[:, 2] >= math.cos(math.radians(settings.max_tilt_degrees))
    normals, anchors = normals[upright], triples[usable][upright][:, 0]
    if len(normals) == 0:
        raise CannotSeeError("table", " (no horizontal surface in the depth image)")
    offsets = (normals * anchors).sum(axis=1)
    scores = (np.abs(sample @ normals.T - offsets[None]) < settings.ransac_threshold).sum(axis=0)
    best = int(np.argmax(scores))
    normal, offset = normals[best], offsets[best]
    refine = points if len(points) <= settings.refine_sample else \
        points[rng.choice(len(points), size=settings.refine_sample, replace=False)]
    count = 0
    for _ in range(2):  # refine: least-squares plane of the inliers (their smallest principal axis)
        inliers = refine[np.abs(refine @ normal - offset) < settings.ransac_threshold]
        if len(inliers) < 3:
            break
        count = len(inliers)
        centre = inliers.mean(axis=0)
        centred = inliers - centre
        _, vectors = np.linalg.eigh(centred.T @ centred)
        normal = vectors[:, 0] * np.sign(vectors[2, 0] + 1e-12)
        offset = float(normal @ centre)
    return TablePlane(np.asarray(normal, float), float(offset), count)


# -- objects --------------------------------------------------------------------------------------
def shadow_points(xy: np.ndarray, heights: np.ndarray, camera: np.ndarray, camera_height: float,
                  cap: float) -> np.ndarray:
    """Each point's position on the table plane moved away from the camera by its shadow, at most `cap`.

    A point at height h, seen from a camera at height H and horizontal distance r, hides the
    table along the ray for h r / (H - h) behind it.
    """
    away = xy - camera[None, :2]
    distance = np.maximum(np.linalg.norm(away, axis=1), 1e-9)
    shadow = heights * distance / np.maximum(camera_height - heights, 1e-3)
    return xy + away / distance[:, None] * np.minimum(np.maximum(shadow, 0.0), cap)[:, None]


@dataclass(frozen=True)
class OcclusionEdges:
    """Pixels where an object's outline ends against something nearer (or the image border).

    `pixel` (M,) are flat indices of the object's pixels, `ahead` (M, 3) the point one pixel
    further along the image (towards the occluder) at that pixel's depth: the direction in which
    the object may continue unseen.
    """

    segment: np.ndarray
    pixel: np.ndarray
    ahead: np.ndarray


def occlusion_edges(observation: Observation, valid: np.ndarray, occluders: np.ndarray,
                    settings: PerceptionSettings) -> OcclusionEdges:
    """Every occluder pixel whose 4-neighbour is another occluder nearer the camera, or lies outside the image.

    `occluders` (H, W) bool marks pixels that can hide something (the objects, the robot); only
    they are visited.
    """
    seg, depth = observation.segmentation.reshape(-1), observation.depth.reshape(-1)
    height, width = observation.segmentation.shape
    flat_valid, flat_occluders = valid.reshape(-1), occluders.reshape(-1)
    candidates = np.flatnonzero(flat_occluders & flat_valid)
    v, u = np.divmod(candidates, width)
    intr = observation.intrinsics
    segments, pixels, ahead = [], [], []
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nv, nu = v + dv, u + du
        inside = (nv >= 0) & (nv < height) & (nu >= 0) & (nu < width)
        neighbour = np.clip(nv, 0, height - 1) * width + np.clip(nu, 0, width - 1)
        nearer = ~flat_valid[neighbour] | (depth[neighbour] < depth[candidates] - settings.occlusion_step)
        hidden = flat_occluders[neighbour] & (seg[neighbour] != seg[candidates]) & nearer
        edge = ~inside | hidden
        ev, eu = v[edge], u[edge]
        z = depth[candidates[edge]].astype(float)
        segments.append(seg[candidates[edge]])
        pixels.append(candidates[edge])
        ahead.append(np.stack([(eu + du - intr.cx) * z / intr.fx, (ev + dv - intr.cy) * z / intr.fy, z], axis=-1))
    world_T_camera = observation.world_T_camera
    ahead_world = np.concatenate(ahead) @ world_T_camera[:3, :3].T + world_T_camera[:3, 3]
    return OcclusionEdges(np.concatenate(segments), np.concatenate(pixels), ahead_world)


def _object(name: str, segment: int, pixels: np.ndarray, points: np.ndarray, rgb: np.ndarray, plane: TablePlane,
            camera: np.ndarray, settings: PerceptionSettings, edges: tuple[np.ndarray, np.ndarray],
            filled: np.ndarray = np.zeros((0, 3)), kind: str = "") -> PerceivedObject:
    heights = plane.height(points)
    raised = heights >= settings.min_height
    if raised.sum() >= 3:  # points on (or under) the plane are the table seen through a mixed edge pixel
        pixels, points, heights = pixels[raised], points[raised], heights[raised]
    projected = points - heights[:, None] * plane.normal[None]
    xy = projected[:, :2]
    seen = convex_hull(xy)
    camera_height = float(plane.height(camera[None])[0])
    extended = shadow_points(xy, np.maximum(heights, 0.0), camera, camera_height, settings.hidden_depth)
    height = float(max(np.percentile(heights, 99.0), 0.0))
    outline = [xy, extended]
    if len(filled):  # mask pixels the sensor lost (dark, shiny, edges), at their nearest seen neighbour's depth
        filled_heights = np.maximum(plane.height(filled), 0.0)
        filled_xy = (filled - filled_heights[:, None] * plane.normal[None])[:, :2]
        outline += [filled_xy, shadow_points(filled_xy, filled_heights, camera, camera_height, settings.hidden_depth)]
    edge_points, edge_ahead = edges
    if len(edge_points):
        # continue along the image direction at the edge pixel's depth, but never below the table:
        # an edge that runs downwards in the world (a bottom edge behind a low occluder) hides little
        step = edge_ahead[:, :2] - edge_points[:, :2]
        run = np.maximum(np.linalg.norm(step, axis=1), 1e-9)
        edge_heights = np.maximum(plane.height(edge_points), 0.0)
        drop = np.maximum(edge_heights - plane.height(edge_ahead), 0.0) / run
        reach = np.minimum(settings.occluded_depth, edge_heights / np.maximum(drop, 1e-9))
        outline.append(edge_points[:, :2] + step / run[:, None] * reach[:, None])
    # fewer vertices keep every later distance test cheap: simplified inside by at most 1 mm, then
    # dilated by the margin plus that millimetre (a circumscribed octagon per vertex) it stays conservative
    hull = simplify_convex(convex_hull(np.concatenate(outline)), SIMPLIFY_TOLERANCE)
    footprint = dilate_polygon(hull, settings.margin + SIMPLIFY_TOLERANCE, segments=8)
    on_top = heights >= height - settings.top_band
    top = simplify_convex(convex_hull(xy[on_top]), 0.001)
    top_z = float(np.median(points[on_top, 2]))
    color = tuple(float(c) for c in rgb.reshape(-1, 3)[pixels].mean(axis=0))
    interior = None
    otype = CATALOG.get(kind or name)
    if otype is not None and otype.container:
        opening = shrink_polygon(top, settings.opening_margin)
        if len(opening) >= 3:
            low = heights < height - settings.top_band
            inside = np.zeros(len(points), bool)
            inside[low] = points_in_polygon_by(xy[low], opening) >= 0.0
            floor_z = float(np.percentile(points[inside, 2], 5.0)) if inside.any() else top_z
            interior = PerceivedInterior(opening, floor_z, top_z, pixels[inside])
    return PerceivedObject(name, segment, pixels, points, seen, footprint, height, top, top_z, pixels[on_top],
                           color, interior, "" if kind == name else kind)


def perceive(observation: Observation, labels: Mapping[int, str], ignore: Collection[int] = (),
             settings: PerceptionSettings = PerceptionSettings(),
             kinds: Mapping[str, str] | None = None) -> PerceivedScene:
    """Build the `PerceivedScene` of one frame (see the module docstring).

    `labels` maps segment ids to object names (the detector's output: instance ids such as
    "mug_2" where a type appears more than once); `kinds` maps such an id to its class ("mug"),
    names missing from it are their own class. `ignore` holds the robot's own segments.
    Vectorised: one pass over the image per object, no per-pixel Python.
    """
    kinds = kinds or {}
    depth = observation.depth
    valid = valid_depth(depth)
    valid[valid] = depth[valid] <= settings.max_depth
    safe_depth = np.where(valid, depth, np.nan)
    points = depth_image_to_world(safe_depth, observation.intrinsics, observation.world_T_camera)
    flat_points = points.reshape(-1, 3)
    segmentation = observation.segmentation.reshape(-1)
    valid_flat = valid.reshape(-1)
    labelled = np.isin(segmentation, np.fromiter(labels.keys(), int, len(labels)))
    own = np.isin(segmentation, np.fromiter(ignore, int)) if ignore else np.zeros_like(labelled)
    free = valid_flat & ~labelled & ~own
    plane = fit_table_plane(flat_points[free], settings)

    free_heights = np.full(len(segmentation), np.inf)
    free_heights[free] = plane.height(flat_points[free])
    table = free & (np.abs(free_heights) < settings.surface_tolerance)
    table_outline = table_outline_of(table.reshape(depth.shape), points)

    camera = np.asarray(observation.world_T_camera[:3, 3], float)
    objects: dict[str, PerceivedObject] = {}
    unusable: dict[str, int] = {}
    order = np.argsort(segmentation, kind="stable")
    ordered = segmentation[order]
    occluders = (labelled | own).reshape(depth.shape)
    outliers = depth_outliers(observation, valid, labelled, settings.outlier_depth)
    edges = occlusion_edges(observation, valid & ~outliers.reshape(depth.shape), occluders, settings)
    unusable_depth: dict[str, int] = {}
    for segment, name in labels.items():
        lo, hi = np.searchsorted(ordered, [segment, segment + 1])
        mask = np.sort(order[lo:hi])  # the detector's pixels of it, with or without depth
        has_depth = valid_flat[mask] & ~outliers[mask]
        pixels = mask[has_depth]
        if len(mask) < settings.min_pixels:
            unusable[name] = int(len(mask))
            continue
        if len(pixels) < settings.min_depth_pixels:
            unusable[name], unusable_depth[name] = int(len(mask)), int(len(pixels))
            continue
        at_edge = edges.segment == segment
        edge_pixels = edges.pixel[at_edge]
        candidate = _object(name, int(segment), pixels, flat_points[pixels], observation.rgb, plane, camera, settings,
                            (flat_points[edge_pixels], edges.ahead[at_edge]),
                            filled_points(observation, mask, has_depth, settings.fill_radius), kinds.get(name, ""))
        if polygon_area(candidate.seen_footprint) <= 0.0:
            unusable[name] = int(len(mask))
            continue
        objects[name] = candidate
    return PerceivedScene(plane, objects, points, table.reshape(depth.shape), table_outline, camera, unusable,
                          unusable_depth=unusable_depth)


def table_outline_of(table: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The table's outline (convex, world x-y) from the pixels of the interior of its mask.

    A pixel on the mask's border is left out: at the table's edge a depth sensor's noise and its
    mixed pixels place a few points centimetres past the edge, and one such point is enough to move
    a convex hull there (and the planning scene's table slab into a robot standing at that edge).
    The interior of the mask is one pixel in from its border, a few millimetres on the table."""
    if not table.any():
        return np.zeros((0, 2))
    interior = ndimage.binary_erosion(table, structure=np.ones((3, 3), bool))
    keep = interior if interior.sum() >= 3 else table
    return convex_hull(points[keep][:, :2])


def depth_outliers(observation: Observation, valid: np.ndarray, labelled: np.ndarray, limit: float) -> np.ndarray:
    """(H*W,) bool: labelled pixels whose depth is more than `limit` from the median depth of their 8-neighbours
    of the same segment that have depth (pixels with no such neighbour are kept).

    Lateral noise lets a pixel at an object's border report its neighbour's depth: the table or
    another object behind it. Such a point lies far behind the object, and through the hull and
    its shadow it would stretch the footprint by decimetres (the top of a bottle's neck took the
    depth of the surface 22 cm behind it). Along the object's own surface neighbours differ by
    far less (a 6 cm ball's silhouette: ~1.5 cm per pixel at 320 x 240).
    """
    height, width = observation.segmentation.shape
    seg, depth = observation.segmentation.reshape(-1), observation.depth.reshape(-1)
    candidates = np.flatnonzero(labelled & valid.reshape(-1))
    v, u = np.divmod(candidates, width)
    flat_valid = valid.reshape(-1)
    around = np.full((len(candidates), 8), np.nan)
    offsets = [(dv, du) for dv in (-1, 0, 1) for du in (-1, 0, 1) if dv or du]
    for k, (dv, du) in enumerate(offsets):
        nv, nu = v + dv, u + du
        inside = (nv >= 0) & (nv < height) & (nu >= 0) & (nu < width)
        neighbour = np.clip(nv, 0, height - 1) * width + np.clip(nu, 0, width - 1)
        same = inside & flat_valid[neighbour] & (seg[neighbour] == seg[candidates])
        around[same, k] = depth[neighbour[same]]
    outliers = np.zeros(len(seg), bool)
    counted = np.isfinite(around).any(axis=1)
    median = np.full(len(candidates), np.nan)
    median[counted] = np.nanmedian(around[counted], axis=1)
    outliers[candidates[counted]] = np.abs(depth[candidates[counted]] - median[counted]) > limit
    return outliers


def filled_points(observation: Observation, mask: np.ndarray, has_depth: np.ndarray, radius: float) -> np.ndarray:
    """World points (M, 3) of an object's mask pixels without depth, each at its nearest depth pixel's depth.

    `mask` holds the object's flat pixel indices, `has_depth` which of them have depth. A pixel
    whose nearest one with depth (of the same object) is farther than `radius` pixels stays out.
    Only the footprint uses these points: no target, top or height comes from an invented depth.
    """
    lost = ~has_depth
    if not lost.any() or not has_depth.any():
        return np.zeros((0, 3))
    width = observation.segmentation.shape[1]
    v, u = np.divmod(mask, width)
    v0, u0 = v.min(), u.min()
    crop = np.ones((v.max() - v0 + 1, u.max() - u0 + 1), bool)  # True: no depth of this object here
    crop[v[has_depth] - v0, u[has_depth] - u0] = False
    distance, (nearest_v, nearest_u) = ndimage.distance_transform_edt(crop, return_indices=True)
    lv, lu = v[lost] - v0, u[lost] - u0
    near = distance[lv, lu] <= radius
    lv, lu = lv[near], lu[near]
    source = (nearest_v[lv, lu] + v0) * width + nearest_u[lv, lu] + u0
    z = observation.depth.reshape(-1)[source].astype(float)
    return pixels_to_world(lu + u0, lv + v0, z, observation.intrinsics, observation.world_T_camera).reshape(-1, 3)
