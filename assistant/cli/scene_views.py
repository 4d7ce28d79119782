"""Looking at scenes: build one from a seed or file, draw boxes and names, list its relations."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from assistant.perception.boxes import Box, boxes_from_segmentation
from assistant.relation import Relation
from assistant.scene.camera import Observation
from assistant.scene.generator import GeneratorConfig, SceneGenerator
from assistant.scene.relations import RelationJudgement, ViewerFrame, judge
from assistant.scene.scene_file import SceneSpec
from assistant.scene.world import World


def scene_from_seed(seed: int, held_out: bool = False) -> SceneSpec:
    """The settled scene a seed gives (its primary relation cycles with the seed)."""
    generator = SceneGenerator(GeneratorConfig(held_out=held_out))
    generated, world = generator.generate(np.random.default_rng(seed), list(Relation)[seed % len(Relation)])
    world.close()
    return generated.spec


@dataclass(frozen=True)
class LabelledView:
    observation: Observation
    boxes: dict[str, Box]


def labelled_view(world: World, spec: SceneSpec) -> LabelledView:
    observation = world.render(spec.viewpoint)
    bodies = {name: handle.body for name, handle in world.objects.items()}
    found = boxes_from_segmentation(observation.segmentation, bodies, min_pixels=1)
    return LabelledView(observation, {name: box for name, (box, _) in found.items()})


def draw_boxes(rgb: np.ndarray, boxes: dict[str, Box], scale: int = 2) -> np.ndarray:
    """The image enlarged by `scale` with each box and its name drawn on it (RGB in, RGB out)."""
    image = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    for index, (name, box) in enumerate(sorted(boxes.items())):
        hue = int(180 * index / max(len(boxes), 1))
        color = cv2.cvtColor(np.uint8([[[hue, 220, 230]]]), cv2.COLOR_HSV2RGB)[0, 0].tolist()
        p0 = (box.u0 * scale, box.v0 * scale)
        p1 = (box.u1 * scale - 1, box.v1 * scale - 1)
        cv2.rectangle(image, p0, p1, color, 2)
        label_origin = (p0[0], max(p0[1] - 4, 12))
        cv2.putText(image, name, label_origin, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, name, label_origin, cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
    return image


def all_relations(world: World, observation: Observation) -> list[RelationJudgement]:
    """The oracle's verdict for every ordered pair of objects, as seen from this camera."""
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    geometries = world.geometries()
    return [judge(geometries[s], geometries[r], viewer) for s in geometries for r in geometries if s != r]
