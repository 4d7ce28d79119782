"""Where the sampler would put the object, judged by the oracle, without moving the arm.

`evaluate_placements` runs the whole robot (seconds per task); this checks the heatmaps and the
sampler alone (a fraction of a second per task) on the same placement tasks: the candidates that
`draw_placements` hands the arm, and the simulated rater's Likert for the held object set down
at the first one (what the arm tries first) and over the first four (its fallbacks). The arm's
reach map is part of the mask, exact IK and planning are not. Sampler settings are compared here
(`assistant eval sampling --draw-order`), on seeds other than the end-to-end evaluation's.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assistant.errors import AssistantError
from assistant.motion.profiles import get_profile
from assistant.motion.reach import load_reach_map
from assistant.pipeline.evaluate import placement_task
from assistant.pipeline.run import (
    held_object_for,
    make_provider,
    robot_holding,
    seen_box,
)
from assistant.pipeline.scene_knowledge import scene_model
from assistant.placement.sampler import SamplerSettings, draw_placements, held_radius
from assistant.relation import Relation
from assistant.scene.relations import ViewerFrame, placement_scores
from assistant.scene.rating import likert_from_score

FALLBACKS = 4
"""Candidates averaged for `likert_fallbacks` (the arm's `max_attempts`)."""


@dataclass(frozen=True)
class SamplingResult:
    seed: int
    relation: Relation
    likert_first: int | None
    """Likert at the first candidate; None when no candidate could be drawn."""
    likert_fallbacks: float | None
    holds_first: bool


@dataclass(frozen=True)
class SamplingReport:
    heatmaps: str
    robot: str
    settings: SamplerSettings
    results: tuple[SamplingResult, ...]

    def to_json(self) -> dict:
        drawn = [r for r in self.results if r.likert_first is not None]
        grouped: dict[Relation, list[SamplingResult]] = defaultdict(list)
        for result in drawn:
            grouped[result.relation].append(result)
        return {
            "heatmaps": self.heatmaps, "robot": self.robot, "settings": asdict(self.settings),
            "tasks": len(self.results), "no_candidate": len(self.results) - len(drawn),
            "likert_first": float(np.mean([r.likert_first for r in drawn])) if drawn else float("nan"),
            "likert_fallbacks": float(np.mean([r.likert_fallbacks for r in drawn])) if drawn else float("nan"),
            "holds_first": float(np.mean([r.holds_first for r in drawn])) if drawn else float("nan"),
            "per_relation": {relation.value: {"tasks": len(rows),
                                              "likert_first": float(np.mean([r.likert_first for r in rows])),
                                              "holds_first": float(np.mean([r.holds_first for r in rows]))}
                             for relation in Relation if (rows := grouped.get(relation))},
        }


def evaluate_sampling(heatmaps: str, count: int, first_seed: int = 0, settings: SamplerSettings | None = None,
                      robot: str = "panda", spatial_weights: Path | None = None,
                      progress: bool = True, scene_knowledge: str = "perceived") -> SamplingReport:
    """Draw candidates for tasks first_seed..first_seed+count-1 and rate them where they lie."""
    settings = settings or SamplerSettings()
    profile = get_profile(robot)
    results = []
    for seed in tqdm(range(first_seed, first_seed + count), desc="sampling", unit="task", disable=not progress):
        instruction, spec = placement_task(seed)
        subject = held_object_for(instruction, spec)
        world = spec.build()
        try:
            arm = robot_holding(world, profile, subject)
            observation = world.render(spec.viewpoint)
            box = seen_box(world, observation, instruction.reference, subject)
            scene = scene_model(world, observation, scene_knowledge, own_segments=(arm.body,))
            provider, _ = make_provider(heatmaps, world, spatial_weights)
            heatmap = provider.predict(observation, instruction.reference, box).of(instruction.relation)
            try:
                candidates, _ = draw_placements(scene, heatmap, instruction.reference, instruction.relation,
                                                held_radius(world.objects[subject].extents), subject,
                                                load_reach_map(arm.kinematics), np.random.default_rng(seed),
                                                settings)
            except AssistantError:
                results.append(SamplingResult(seed, instruction.relation, None, None, False))
                continue
            points = np.array([c.point for c in candidates[:FALLBACKS]])
            scores = placement_scores(points, world.geometry(instruction.reference),
                                      ViewerFrame.from_camera_pose(observation.world_T_camera),
                                      subject_radius=held_radius(world.objects[subject].extents),
                                      subject_height=float(world.objects[subject].extents[2]))
            asked = scores[instruction.relation.channel]
            likerts = [likert_from_score(float(s), bool(s > 0.5)) for s in asked]
            results.append(SamplingResult(seed, instruction.relation, likerts[0], float(np.mean(likerts)),
                                          bool(asked[0] > 0.5)))
        finally:
            world.close()
    return SamplingReport(heatmaps, robot, settings, tuple(results))
