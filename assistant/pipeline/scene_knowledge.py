"""Where the decision stages' scene model comes from: the camera (`perceived`, the default) or the simulator (`oracle`).

    scene = scene_model(world, observation, "perceived", own_segments=(robot.body,))

`perceived` builds the `PerceivedScene` from the frame (`assistant.perception.scene_model`); the
only thing taken from the simulator is what a detector would say: the name of each segment id
(`detector_labels`). `oracle` fills the same type with the simulator's exact boxes, tops and
interiors: the knowledge the assistant had before it perceived the scene, kept only as an upper
bound and always labelled as such. This module is the oracle mode's adapter, the one place below
the CLI that turns `World` geometry into decision input.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from assistant.errors import UsageError
from assistant.perception.scene_model import (
    PerceivedInterior,
    PerceivedObject,
    PerceivedScene,
    PerceptionSettings,
    TablePlane,
    perceive,
)
from assistant.perception.projection import depth_image_to_world
from assistant.scene.camera import Observation
from assistant.scene.depth_sensor import valid_depth
from assistant.scene.world import TABLE_HEIGHT, TABLE_TOP_CENTER, TABLE_TOP_SIZE, World

SCENE_KNOWLEDGE_CHOICES = ("perceived", "oracle")
"""`--scene-knowledge`: the camera's model (default), or the simulator's exact geometry (an upper bound)."""


def detector_labels(world: World, observation: Observation) -> dict[int, str]:
    """What an object detector would report: the name of every object segment in the frame."""
    present = set(np.unique(observation.segmentation).tolist())
    return {handle.body: name for name, handle in world.objects.items() if handle.body in present}


def detector_classes(world: World) -> dict[str, str]:
    """The class a detector gives each instance: object id -> catalog type ("mug_2" -> "mug")."""
    return {name: handle.otype.name for name, handle in world.objects.items()}


def scene_model(world: World, observation: Observation, knowledge: str, own_segments: Collection[int] = (),
                settings: PerceptionSettings = PerceptionSettings()) -> PerceivedScene:
    """The scene model the decisions use, by `--scene-knowledge`."""
    if knowledge == "perceived":
        return perceive(observation, detector_labels(world, observation), own_segments, settings,
                        detector_classes(world))
    if knowledge == "oracle":
        return oracle_scene(world, observation)
    raise UsageError(f"--scene-knowledge {knowledge!r}: choose one of {', '.join(SCENE_KNOWLEDGE_CHOICES)}")


def oracle_scene(world: World, observation: Observation) -> PerceivedScene:
    """The exact scene in the perceived model's type: every object (seen or not) with its true geometry.

    Exactly what the sampler read before the scene was perceived: the support pixels are all of
    the reference's pixels, the outlines the true footprint and interior, the table's pixels the
    table's segment.
    """
    valid = valid_depth(observation.depth).reshape(-1)
    points = depth_image_to_world(np.where(valid.reshape(observation.depth.shape), observation.depth, np.nan),
                                  observation.intrinsics, observation.world_T_camera)
    flat = points.reshape(-1, 3)
    segmentation = observation.segmentation.reshape(-1)
    rgb = observation.rgb.reshape(-1, 3)
    objects = {}
    for name, handle in world.objects.items():
        geometry = world.geometry(name)
        pixels = np.flatnonzero((segmentation == handle.body) & valid)
        footprint = geometry.footprint()
        interior = None
        if geometry.interior is not None:
            interior = PerceivedInterior(geometry.interior.footprint(), geometry.interior.z_min, geometry.z_max, pixels)
        color = tuple(float(c) for c in rgb[pixels].mean(axis=0)) if len(pixels) else (0.0, 0.0, 0.0)
        objects[name] = PerceivedObject(name, handle.body, pixels, flat[pixels], footprint, footprint,
                                        geometry.z_max - TABLE_HEIGHT, footprint, geometry.z_max, pixels, color,
                                        interior, "" if handle.otype.name == name else handle.otype.name)
    (cx, cy), (sx, sy) = TABLE_TOP_CENTER, TABLE_TOP_SIZE
    outline = np.array([[cx - sx / 2, cy - sy / 2], [cx + sx / 2, cy - sy / 2], [cx + sx / 2, cy + sy / 2],
                        [cx - sx / 2, cy + sy / 2]])
    table = ((segmentation == world.table) & valid).reshape(observation.depth.shape)
    plane = TablePlane(np.array([0.0, 0.0, 1.0]), TABLE_HEIGHT, int(table.sum()))
    return PerceivedScene(plane, objects, points, table, outline, np.asarray(observation.world_T_camera[:3, 3]),
                          source="oracle")
