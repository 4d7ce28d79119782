"""Placement success over seeded scenes: the arm's end-to-end score per relation.

Task i is built from generated scene i (its primary relation cycles through the six): the scene's
primary reference stays on the table, its primary subject leaves the table and starts in the
gripper, and the instruction asks to put it back in the primary relation. So every task is
feasible by construction (the generator just made that relation with those two objects).

Two task sets share these tasks (`TASK_SETS`):
- "standard": the generated scene as it is: 1-5 seen object types on a seen tablecloth, the
  oblique camera;
- "cluttered": the same task in a harder scene (`cluttered_task`): test-only object types added
  as distractors until 5-8 objects stand on the table, a held-out tablecloth, and the camera
  turned 8-25 degrees to either side and raised to 32-62 degrees. The distractors keep clear of
  every object and of the spot the subject came from, so the task stays feasible.
"""

from __future__ import annotations

import math
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from assistant.errors import AssistantError
from assistant.executors import Executor, LocalExecutor
from assistant.language.instruction import Instruction
from assistant.pipeline.run import RunRequest, run_instruction
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG, object_types
from assistant.scene.generator import GeneratorConfig, SceneGenerator
from assistant.scene.geometry import OrientedBox, polygon_gap
from assistant.scene.scene_file import PlacedObject, SceneSpec
from assistant.scene.sensing import SensorSettings
from assistant.scene.surfaces import tablecloths
from assistant.scene.world import WORKSPACE

TASK_SETS = ("standard", "cluttered")
"""The scenes `eval placement` runs its tasks in (see the module docstring)."""
CLUTTER_OBJECTS = (5, 8)
"""Objects on the table (the reference included, the held subject not) of a cluttered task."""
CLUTTER_AZIMUTH = (8.0, 25.0)
"""Degrees the cluttered tasks' camera turns from the oblique view, to either side."""
CLUTTER_ELEVATION = (32.0, 62.0)
"""Degrees above the horizon of the cluttered tasks' camera."""
CLUTTER_GAP = 0.03
"""Metres each added distractor keeps from every other footprint and from the subject's spot."""


def placement_task(seed: int, gripper_width: float = 0.08) -> tuple[Instruction, SceneSpec]:
    """The instruction and scene of task `seed` (see the module docstring).

    Scenes whose subject is wider than `gripper_width` across its narrow side (the teddy bear for
    a Panda hand) are redrawn from the same generator: a robot cannot be asked to place what it
    cannot hold.
    """
    instruction, spec, _ = _generated_task(seed, gripper_width)
    return instruction, spec


def task_for(task_set: str, seed: int) -> tuple[Instruction, SceneSpec]:
    """Task `seed` of the set `task_set` (one of `TASK_SETS`)."""
    if task_set == "standard":
        return placement_task(seed)
    if task_set == "cluttered":
        return cluttered_task(seed)
    raise ValueError(f"unknown task set {task_set!r}; choose one of {', '.join(TASK_SETS)}")


def cluttered_task(seed: int, gripper_width: float = 0.08) -> tuple[Instruction, SceneSpec]:
    """Task `seed` (the same instruction as `placement_task`) in a cluttered scene.

    Test-only types (never in a training scene) are added, in shuffled order, at random free
    spots of the workspace until the table holds a drawn 5-8 objects (`CLUTTER_OBJECTS`), or at
    least two more than the task's own scene where that is more; a type that finds no spot
    `CLUTTER_GAP` clear of every footprint and of the spot the subject was taken from is left
    out. The tablecloth is a held-out one, the camera the oblique one turned by
    `CLUTTER_AZIMUTH` to a random side and raised to `CLUTTER_ELEVATION` (the whole workspace
    stays in its image). Deterministic in `seed`, independent of every other task.
    """
    instruction, spec, subject = _generated_task(seed, gripper_width)
    rng = np.random.default_rng([seed, 0xC1077E4])
    wanted = min(max(int(rng.integers(CLUTTER_OBJECTS[0], CLUTTER_OBJECTS[1] + 1)), len(spec.objects) + 2),
                 CLUTTER_OBJECTS[1])
    keep_clear = [_placed_footprint(o) for o in (*spec.objects, subject)]
    objects = list(spec.objects)
    distractors = [t for t in object_types(held_out=True) if t.name not in {o.name for o in objects}]
    rng.shuffle(distractors)
    (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
    for otype in distractors:
        if len(objects) >= wanted:
            break
        for _ in range(60):
            yaw = float(rng.uniform(-math.pi, math.pi))
            placed = PlacedObject(otype.name, (float(rng.uniform(x_lo + 0.04, x_hi - 0.04)),
                                               float(rng.uniform(y_lo + 0.04, y_hi - 0.04))), yaw)
            footprint = _placed_footprint(placed)
            if all(polygon_gap(footprint, other) >= CLUTTER_GAP for other in keep_clear):
                objects.append(placed)
                keep_clear.append(footprint)
                break
    side = 1.0 if rng.random() < 0.5 else -1.0
    viewpoint = replace(spec.viewpoint, name="cluttered",
                        azimuth=side * float(rng.uniform(*CLUTTER_AZIMUTH)),
                        elevation=float(rng.uniform(*CLUTTER_ELEVATION)))
    cloths = tablecloths(held_out=True)
    tablecloth = cloths[int(rng.integers(len(cloths)))].name
    return instruction, replace(spec, objects=tuple(objects), viewpoint=viewpoint, tablecloth=tablecloth)


def _placed_footprint(placed: PlacedObject) -> np.ndarray:
    """The footprint of a placed object's box, at its catalog size times its scale."""
    size = np.asarray(CATALOG[placed.name].size, dtype=float)
    if placed.scale is not None:
        size = size * np.asarray(placed.scale)
    return OrientedBox.upright((placed.position[0], placed.position[1], 0.0), tuple(size), placed.yaw).footprint()


def _generated_task(seed: int, gripper_width: float) -> tuple[Instruction, SceneSpec, PlacedObject]:
    """The instruction, the scene without the subject, and the subject where the generator had put it."""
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
    subject = next(o for o in spec.objects if o.name == generated.subject)
    text = f"place the {generated.subject} {relation.phrase} the {generated.reference}"
    return Instruction(generated.subject, generated.reference, relation, text), replace(spec, objects=objects), subject


@dataclass(frozen=True)
class PlacementResult:
    seed: int
    relation: Relation
    success: bool
    likert: int | None
    status: str
    seconds: float
    objects: int = 0
    """Objects on the table (the held subject not counted)."""


@dataclass(frozen=True)
class PlacementReport:
    robot: str
    heatmaps: str
    results: tuple[PlacementResult, ...]
    sensor: SensorSettings = SensorSettings()
    scene_knowledge: str = "perceived"
    """"perceived" or "oracle" (the simulator's exact geometry: an upper bound)."""
    task_set: str = "standard"
    """One of `TASK_SETS`: the scenes the tasks ran in."""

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
            "scene_knowledge": self.scene_knowledge, "task_set": self.task_set, "trials": n,
            "success": sum(r.success for r in self.results) / n if n else float("nan"),
            "likert": float(np.mean([r.likert for r in self.results if r.likert is not None] or [np.nan])),
            "median_seconds": float(np.median(seconds)) if seconds else float("nan"),
            "per_relation": self.per_relation(),
            "failures": dict(Counter(r.status for r in self.results if not r.success)),
            "results": [{"seed": r.seed, "relation": r.relation.value, "success": r.success, "likert": r.likert,
                         "status": r.status, "seconds": round(r.seconds, 2), "objects": r.objects}
                        for r in self.results],
        }


def evaluate_placements(robot: str, heatmaps: str, count: int, first_seed: int = 0, progress: bool = True,
                        spatial_weights: Path | None = None, sensor: SensorSettings = SensorSettings(),
                        scene_knowledge: str = "perceived", task_set: str = "standard",
                        executor: Executor | None = None) -> PlacementReport:
    """Run `count` tasks (seeds first_seed...) of `task_set` through the whole pipeline and collect the outcomes.

    Task `seed` seeds its placement draw and its sensor noise, so two sensor models meet the same scenes, and
    each task is one item of `executor` (default: here, one after another): the report lists them by seed
    whichever order they finished in.
    """
    weights = Path(spatial_weights).resolve() if spatial_weights is not None else None
    jobs = [_PlacementJob(seed, robot, heatmaps, weights, sensor, scene_knowledge, task_set)
            for seed in range(first_seed, first_seed + count)]
    results: list[PlacementResult | None] = [None] * len(jobs)
    executor = executor or LocalExecutor()
    bar = tqdm(total=len(jobs), desc=f"{robot} places", unit="task", disable=not progress)
    if executor.name != "local":
        bar.set_postfix_str(executor.describe())
    try:
        for position, result in executor.map(_placement_item, jobs):
            results[position] = result
            bar.update(1)
    finally:
        bar.close()
    return PlacementReport(robot, heatmaps, tuple(r for r in results if r is not None), sensor, scene_knowledge,
                           task_set)


@dataclass(frozen=True)
class _PlacementJob:
    seed: int
    robot: str
    heatmaps: str
    spatial_weights: Path | None
    sensor: SensorSettings
    scene_knowledge: str
    task_set: str


def _placement_item(state: None, job: _PlacementJob) -> PlacementResult:
    """One item: task `job.seed` end to end; an expected failure is a result, not an exception."""
    instruction, spec = task_for(job.task_set, job.seed)
    started = time.perf_counter()
    try:
        trial = run_instruction(RunRequest(instruction, spec, f"task {job.seed}", robot=job.robot,
                                           heatmaps=job.heatmaps, spatial_weights=job.spatial_weights, seed=job.seed,
                                           sensor=job.sensor, scene_knowledge=job.scene_knowledge))
    except AssistantError as error:
        return PlacementResult(job.seed, instruction.relation, False, None, f"{type(error).__name__}: {error}",
                               time.perf_counter() - started, len(spec.objects))
    return PlacementResult(job.seed, instruction.relation, trial.success,
                           trial.rating.likert if trial.rating else None, trial.status, time.perf_counter() - started,
                           len(spec.objects))
