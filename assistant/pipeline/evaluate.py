"""Placement success over seeded scenes: the arm's end-to-end score per relation.

Task i is built from generated scene i (its primary relation cycles through the six): the scene's
primary reference stays on the table, its primary subject leaves the table and starts in the
gripper, and the instruction asks to put it back in the primary relation. So every task is
feasible by construction (the generator just made that relation with those two objects).
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assistant.errors import AssistantError
from assistant.language.instruction import Instruction
from assistant.pipeline.run import RunRequest, run_instruction
from assistant.relation import Relation
from assistant.scene.generator import GeneratorConfig, SceneGenerator
from assistant.scene.scene_file import SceneSpec
from assistant.scene.sensing import SensorSettings


def placement_task(seed: int, gripper_width: float = 0.08) -> tuple[Instruction, SceneSpec]:
    """The instruction and scene of task `seed` (see the module docstring).

    Scenes whose subject is wider than `gripper_width` across its narrow side (the teddy bear for
    a Panda hand) are redrawn from the same generator: a robot cannot be asked to place what it
    cannot hold.
    """
    relation = list(Relation)[seed % len(Relation)]
    rng = np.random.default_rng(seed)
    generator = SceneGenerator(GeneratorConfig())
    while True:
        generated, world = generator.generate(rng, relation)
        across = min(world.objects[generated.subject].extents[:2])
        world.close()
        if across <= gripper_width:
            break
    spec = generated.spec
    objects = tuple(o for o in spec.objects if o.name != generated.subject)
    text = f"place the {generated.subject} {relation.phrase} the {generated.reference}"
    return Instruction(generated.subject, generated.reference, relation, text), replace(spec, objects=objects)


@dataclass(frozen=True)
class PlacementResult:
    seed: int
    relation: Relation
    success: bool
    likert: int | None
    status: str
    seconds: float


@dataclass(frozen=True)
class PlacementReport:
    robot: str
    heatmaps: str
    results: tuple[PlacementResult, ...]
    sensor: SensorSettings = SensorSettings()
    scene_knowledge: str = "perceived"
    """"perceived" or "oracle" (the simulator's exact geometry: an upper bound)."""

    def per_relation(self) -> dict[str, dict[str, float]]:
        grouped: dict[Relation, list[PlacementResult]] = defaultdict(list)
        for result in self.results:
            grouped[result.relation].append(result)
        table = {}
        for relation in Relation:
            rows = grouped.get(relation, [])
            if rows:
                likerts = [r.likert for r in rows if r.likert is not None]
                table[relation.value] = {"trials": len(rows), "success": sum(r.success for r in rows) / len(rows),
                                         "likert": float(np.mean(likerts)) if likerts else float("nan")}
        return table

    def to_json(self) -> dict:
        n = len(self.results)
        seconds = sorted(r.seconds for r in self.results)
        return {
            "robot": self.robot, "heatmaps": self.heatmaps, "sensor": self.sensor.to_json(),
            "scene_knowledge": self.scene_knowledge, "trials": n,
            "success": sum(r.success for r in self.results) / n if n else float("nan"),
            "likert": float(np.mean([r.likert for r in self.results if r.likert is not None] or [np.nan])),
            "median_seconds": float(np.median(seconds)) if seconds else float("nan"),
            "per_relation": self.per_relation(),
            "failures": dict(Counter(r.status for r in self.results if not r.success)),
            "results": [{"seed": r.seed, "relation": r.relation.value, "success": r.success, "likert": r.likert,
                         "status": r.status, "seconds": round(r.seconds, 2)} for r in self.results],
        }


def evaluate_placements(robot: str, heatmaps: str, count: int, first_seed: int = 0, progress: bool = True,
                        spatial_weights: Path | None = None, sensor: SensorSettings = SensorSettings(),
                        scene_knowledge: str = "perceived") -> PlacementReport:
    """Run `count` tasks (seeds first_seed...) through the whole pipeline and collect the outcomes.

    Task `seed` seeds its placement draw and its sensor noise, so two sensor models meet the same scenes.
    """
    results = []
    for seed in tqdm(range(first_seed, first_seed + count), desc=f"{robot} places", unit="task", disable=not progress):
        instruction, spec = placement_task(seed)
        started = time.perf_counter()
        try:
            trial = run_instruction(RunRequest(instruction, spec, f"task {seed}", robot=robot, heatmaps=heatmaps,
                                               spatial_weights=spatial_weights, seed=seed, sensor=sensor,
                                               scene_knowledge=scene_knowledge))
        except AssistantError as error:
            results.append(PlacementResult(seed, instruction.relation, False, None,
                                           f"{type(error).__name__}: {error}", time.perf_counter() - started))
            continue
        results.append(PlacementResult(seed, instruction.relation, trial.success, trial.rating.likert if trial.rating else None,
                                       trial.status, time.perf_counter() - started))
    return PlacementReport(robot, heatmaps, tuple(results), sensor, scene_knowledge)
