"""The oracle as a teacher: what a perfect graded RelNet's field would be, for a diagnostic.

Spatial-RelNet learns nothing but its teacher's field, so training it once on a perfect field
separates what RelNet's mistakes cost the maps from what the learner itself loses (its
architecture, the sampled loss, a few hundred images, generalising to unseen objects). The
perfect field of an (image, reference): for every stride-8 cell, the mean over its pixels of the
oracle's clarity of each relation for a small subject set down there, `clip(2 (score - 0.5), 0,
1)`, the target a graded RelNet is trained to (`scene/relations.py`). The scores are those of the
test split's ground truth (`dataset.ground_truth.placement_region`): the free surface lifted to
3-D with the depth image, zero elsewhere. So unlike any RelNet field this one also knows which
surface is free and where the table ends.

`anywhere=True` takes that knowledge away, to tell how much of the learner's gain it is: every
pixel gets a score, the table and the reference at their depth as before, every other pixel (other
objects, floor, background) at the point where its ray meets the table's plane, as if the subject
stood there with nothing in the way. That is closer to what a RelNet can know: it judges a
subject implanted anywhere in the image, over an object or off the table alike.

This uses the 3-D scene, i.e. labels: it is an upper bound for the learner, not the paper's
method. The scene is rebuilt from the dataset's settled scene file (no physics) and rendered again
at the image's viewpoint; `rendered_rgb` lets a test check that this is the image the dataset holds.
"""

from __future__ import annotations

import numpy as np

from assistant.dataset.format import Dataset
from assistant.dataset.ground_truth import clarity_on_grid, placement_region
from assistant.perception.projection import depth_image_to_world, pixels_to_world
from assistant.relation import Relation
from assistant.scene.camera import CameraSettings, Observation
from assistant.scene.geometry import ObjectGeometry
from assistant.scene.relations import ViewerFrame, placement_scores
from assistant.scene.scene_file import load_scene
from assistant.scene.world import TABLE_HEIGHT, World


class OracleFields:
    """Fields (P, 6, Hf, Wf) of an image's (reference, subject) pairs; reuses one world per scene.

    The subject does not enter the oracle's field (it scores a small generic subject), so every
    pair of one reference gets the same field. Close it (or use `with`) to free the simulation.
    """

    def __init__(self, dataset: Dataset, grid: tuple[int, int], anywhere: bool = False) -> None:
        self.dataset = dataset
        self.grid = grid
        self.anywhere = anywhere
        self._scene: int | None = None
        self._world: World | None = None

    def __enter__(self) -> "OracleFields":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
        self._world, self._scene = None, None

    def _world_of(self, scene: int) -> World:
        if self._scene != scene:
            self.close()
            spec = load_scene(self.dataset.folder / "scenes" / f"{scene:06d}.json")
            camera = CameraSettings(self.dataset.manifest.width, self.dataset.manifest.height)
            self._world, self._scene = spec.build(camera=camera, settle=False), scene
        return self._world

    def _observation(self, record) -> tuple[World, Observation]:
        world = self._world_of(record.scene)
        return world, world.render(record.viewpoint)

    def rendered_rgb(self, record) -> np.ndarray:
        """The image as rendered again from the scene file (uint8 H x W x 3)."""
        return self._observation(record)[1].rgb

    def image_fields(self, record, pairs: list[tuple[str, str]]) -> np.ndarray:
        hf, wf = self.grid
        if not pairs:
            return np.zeros((0, len(Relation), hf, wf), np.float32)
        world, observation = self._observation(record)
        viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
        by_reference: dict[str, np.ndarray] = {}
        for reference, _ in pairs:
            if reference not in by_reference:
                geometry, body = world.geometry(reference), world.objects[reference].body
                if self.anywhere:
                    region = _scores_everywhere(observation, geometry, body, world.table, viewer)
                else:
                    region = placement_region(observation, geometry, body, world.table, viewer)
                by_reference[reference] = clarity_on_grid(region, self.grid)
        return np.stack([by_reference[reference] for reference, _ in pairs]).astype(np.float32)


def table_plane_points(observation: Observation, height: float = TABLE_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) points where each pixel's ray meets the plane z = `height`, and (H, W) where it does (ahead)."""
    origin = observation.world_T_camera[:3, 3]
    v, u = np.mgrid[0:observation.depth.shape[0], 0:observation.depth.shape[1]]
    direction = pixels_to_world(u, v, np.ones(u.shape), observation.intrinsics, observation.world_T_camera) - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - origin[2]) / direction[..., 2]
    hits = np.isfinite(t) & (t > 0)
    return origin + np.where(hits, t, 0.0)[..., None] * direction, hits


def _scores_everywhere(observation: Observation, reference: ObjectGeometry, reference_body: int, table_body: int,
                       viewer: ViewerFrame) -> np.ndarray:
    """Oracle scores (6, H, W) at every pixel: seen free surface at its depth, the rest on the table's plane."""
    seen = depth_image_to_world(observation.depth, observation.intrinsics, observation.world_T_camera)
    plane, hits = table_plane_points(observation)
    free = (observation.segmentation == table_body) | (observation.segmentation == reference_body)
    points = np.where(free[..., None], seen, plane)
    scores = placement_scores(points, reference, viewer)
    return np.where((free | hits)[None], scores, 0.0).astype(np.float32)
