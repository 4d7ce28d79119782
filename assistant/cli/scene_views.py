"""Looking at scenes: build one from a seed or file, draw boxes and names, list its relations."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from assistant.perception.boxes import Box, boxes_from_segmentation
from assistant.relation import Relation
from assistant.scene.camera import Observation
from assistant.scene.relations import RelationJudgement, ViewerFrame, judge
from assistant.scene.scene_file import SceneSpec
from assistant.scene.world import World


@dataclass(frozen=True)
class LabelledView:
    observation: Observation
    boxes: dict[str, Box]


def labelled_view(world: World, spec: SceneSpec) -> LabelledView:
    observation = world.render(spec.viewpoint)
    bodies = {name: handle.body for name, handle in world.objects.items()}
    found = boxes_from_segmentation(observation.segmentation, bodies, min_pixels=1)
    return LabelledView(observation, {name: box for name, (box, _) in found.items()})


@dataclass(frozen=True)
class ResolvedView:
    """What an instruction's words mean in a scene: the question (or the choice) and the candidates' ids."""

    said: str
    """The clarification question, or "the red mug: mug_1" when the words pick one object."""
    candidates: tuple[str, ...]
    labels: tuple[str, ...]

    def to_json(self) -> dict:
        return {"said": self.said, "candidates": [{"number": i + 1, "object": name, "label": label} for i, (name, label)
                                                  in enumerate(zip(self.candidates, self.labels))]}


def resolved_view(world: World, observation: Observation, instruction) -> ResolvedView:
    """Resolve the instruction's words from the camera as `assistant run` does (the reference, or the subject when
    it stands on the table and the reference is settled), with nobody in the gripper."""
    from assistant.pipeline.referring import ClarificationNeeded, resolve_slots
    from assistant.pipeline.scene_knowledge import scene_model

    scene = scene_model(world, observation, "perceived")
    kinds = {handle.otype.name for handle in world.objects.values()}
    pick = instruction.subject in kinds
    try:
        subject, reference = resolve_slots(instruction, scene, observation, held=None, pick=pick)
    except ClarificationNeeded as error:
        question = error.clarification
        return ResolvedView(question.question, tuple(c.object_id for c in question.candidates),
                            tuple(c.label.phrase(question.kind) for c in question.candidates))
    slot = "subject" if pick and instruction.subject_description is not None else "reference"
    chosen = subject if slot == "subject" else reference
    words = instruction.described(slot).phrase()
    return ResolvedView(f"{words}: {chosen}", (chosen,), (words,))


def draw_boxes(rgb: np.ndarray, boxes: dict[str, Box], scale: int = 2, caption: str | None = None) -> np.ndarray:
    """The image enlarged by `scale` with each box and its name drawn on it (RGB in, RGB out), and a caption."""
    image = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    if caption:  # on a dark band along the top, where the room's wall is
        cv2.rectangle(image, (0, 0), (image.shape[1] - 1, 30), (40, 40, 40), -1)
        cv2.putText(image, caption, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    for index, (name, box) in enumerate(sorted(boxes.items())):
        hue = int(180 * index / max(len(boxes), 1))
        color = cv2.cvtColor(np.uint8([[[hue, 220, 230]]]), cv2.COLOR_HSV2RGB)[0, 0].tolist()
        p0 = (box.u0 * scale, box.v0 * scale)
        p1 = (box.u1 * scale - 1, box.v1 * scale - 1)
        cv2.rectangle(image, p0, p1, color, 2)
        size = 0.9 if name.isdigit() else 0.5  # candidate numbers are read from afar
        label_origin = (p0[0], max(p0[1] - 4, 12))
        cv2.putText(image, name, label_origin, cv2.FONT_HERSHEY_SIMPLEX, size, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, name, label_origin, cv2.FONT_HERSHEY_SIMPLEX, size, color, 2 if name.isdigit() else 1,
                    cv2.LINE_AA)
    return image


def all_relations(world: World, observation: Observation) -> list[RelationJudgement]:
    """The oracle's verdict for every ordered pair of objects, as seen from this camera."""
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    geometries = world.geometries()
    return [judge(geometries[s], geometries[r], viewer) for s in geometries for r in geometries if s != r]
