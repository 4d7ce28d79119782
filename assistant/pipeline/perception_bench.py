"""`assistant bench perception`: how fast and how right the perceived scene model and planning scene are.

    report = bench_perception("panda", frames=20, first_seed=0)

Each frame is placement task `seed`'s scene with the robot at home holding its subject (as
`assistant run` sees it), rendered at 320 x 240. Timed per frame: `perceive` (the scene model)
and `PlanningScene.update` (the collision bodies); the planning robot is loaded once per robot,
as a running system would, and reported apart. Measured against the simulator's truth (this
module is a rater, so it may read `World` geometry):

- footprints: the fraction of each object's true footprint that the perceived (conservative)
  footprint covers, how much larger it is, and how far the true footprint reaches outside it;
- collisions: random arm configurations checked in the planning scene and in the exact world,
  counting false collisions (the planning scene says blocked, the world is free) and missed
  ones (the planning scene says free, the world collides).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from assistant.motion.planning import get_collision_fn, world_obstacles
from assistant.motion.planning_scene import HeldShape, PlanningScene
from assistant.motion.profiles import get_profile
from assistant.perception.polygons import convex_hull, points_in_polygon_by, polygon_area
from assistant.perception.scene_model import PerceivedScene, PerceptionSettings, perceive
from assistant.pipeline.evaluate import placement_task
from assistant.pipeline.run import robot_holding
from assistant.pipeline.scene_knowledge import detector_labels
from assistant.scene.bullet import p
from assistant.scene.camera import CameraSettings
from assistant.scene.geometry import signed_distance_to_polygon
from assistant.scene.world import World

RAY_STEP = 0.002
"""Metres between the vertical rays that trace a true footprint."""


@dataclass(frozen=True)
class TracedShape:
    """An object's true shape seen from straight above: its footprint and its top."""

    outline: np.ndarray
    """(K, 2) CCW hull of where vertical rays hit its collision shape."""
    top_z: float
    """World z of the highest hit."""


def trace_from_above(world: World, name: str, step: float = RAY_STEP) -> TracedShape:
    """Vertical rays over the object's bounding box: exact for every shape (meshes, a tilted teddy, a
    mug's handle), unlike the box; rays report their first four hits, so an object under another is
    traced too."""
    body = world.objects[name].body
    low, high = (np.asarray(v) for v in p.getAABB(body, physicsClientId=world.client))
    xs, ys = np.meshgrid(np.arange(low[0] - step, high[0] + step, step), np.arange(low[1] - step, high[1] + step, step))
    starts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, high[2] + 0.05)], axis=1)
    ends = starts.copy()
    ends[:, 2] = low[2] - 0.01
    hits = []
    for first in range(0, len(starts), 8192):
        batch_from, batch_to = starts[first:first + 8192].tolist(), ends[first:first + 8192].tolist()
        for number in range(4):
            for hit in p.rayTestBatch(batch_from, batch_to, reportHitNumber=number, physicsClientId=world.client):
                if hit[0] == body:
                    hits.append(hit[3])
    if len(hits) < 3:
        geometry = world.geometry(name)
        return TracedShape(geometry.footprint(), geometry.z_max)
    hits = np.array(hits)
    return TracedShape(convex_hull(hits[:, :2]), float(hits[:, 2].max()))


def true_outline(world: World, name: str) -> np.ndarray:
    """The object's true footprint (K, 2), CCW (`trace_from_above`)."""
    return trace_from_above(world, name).outline


@dataclass(frozen=True)
class FootprintError:
    """One perceived footprint against the truth."""

    name: str
    covered: float
    """Fraction of the true footprint's area inside the perceived footprint."""
    area_ratio: float
    """Perceived area / true area."""
    max_outside: float
    """Metres the true footprint reaches outside the perceived one (0: covered)."""
    seen_max_outside: float
    """The same for the footprint of the seen points alone (no shadow, occlusion or margin)."""


def footprint_errors(world: World, scene: PerceivedScene, exclude: tuple[str, ...] = ()) -> list[FootprintError]:
    """Every perceived object's footprint against its true one (see `FootprintError`)."""
    errors = []
    for name, perceived in scene.objects.items():
        if name in exclude or name not in world.objects:
            continue
        truth = true_outline(world, name)
        low, high = truth.min(axis=0), truth.max(axis=0)
        xs, ys = np.meshgrid(np.arange(low[0], high[0], 0.002), np.arange(low[1], high[1], 0.002))
        grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
        grid = grid[points_in_polygon_by(grid, truth) >= 0]
        covered = float((points_in_polygon_by(grid, perceived.footprint) >= 0).mean()) if len(grid) else 1.0
        outside = float(max(signed_distance_to_polygon(truth, perceived.footprint).max(), 0.0))
        seen_outside = float(max(signed_distance_to_polygon(truth, perceived.seen_footprint).max(), 0.0))
        errors.append(FootprintError(name, covered, polygon_area(perceived.footprint) / max(polygon_area(truth), 1e-9),
                                     outside, seen_outside))
    return errors


@dataclass(frozen=True)
class CollisionAgreement:
    checks: int
    false_collisions: int
    """The planning scene says "collides", the exact world says free."""
    missed_collisions: int
    """The planning scene says free, the exact world says "collides"."""


def collision_agreement(world: World, robot, planning: PlanningScene, rng: np.random.Generator,
                        checks: int) -> CollisionAgreement:
    """Random configurations near the table (home plus noise) checked in both worlds."""
    kin = robot.kinematics
    exact = get_collision_fn(robot, world_obstacles(robot), self_collisions=False)
    perceived = get_collision_fn(planning.robot, world_obstacles(planning.robot), self_collisions=False)
    false = missed = 0
    with robot.saved_state(), planning.robot.saved_state():
        for _ in range(checks):
            q = np.clip(kin.home + rng.normal(0.0, 0.8, kin.dof), kin.lower, kin.upper)
            truth, seen = exact(q), perceived(q)
            false += int(seen and not truth)
            missed += int(truth and not seen)
    return CollisionAgreement(checks, false, missed)


def bench_perception(robot: str = "panda", frames: int = 20, first_seed: int = 0, collision_checks: int = 0,
                     settings: PerceptionSettings = PerceptionSettings()) -> dict:
    """Median build times over `frames` frames, footprint errors and (optionally) collision agreement."""
    profile = get_profile(robot)
    model_s, scene_s, robot_s, cpu_s = [], [], [], []
    errors: list[FootprintError] = []
    agreement = [0, 0, 0]
    load_before = os.getloadavg()
    for seed in range(first_seed, first_seed + frames):
        instruction, spec = placement_task(seed)
        world = spec.build(camera=CameraSettings(320, 240))
        try:
            arm = robot_holding(world, profile, instruction.subject)
            observation = world.render(spec.viewpoint)
            labels = detector_labels(world, observation)
            started, cpu = time.perf_counter(), time.process_time()
            scene = perceive(observation, labels, (arm.body,), settings)
            model_s.append(time.perf_counter() - started)
            cpu_model = time.process_time() - cpu
            started = time.perf_counter()
            planning = PlanningScene(profile, HeldShape(instruction.subject, world.objects[instruction.subject].otype))
            robot_s.append(time.perf_counter() - started)
            try:
                cpu = time.process_time()
                report = planning.update(scene, exclude=(instruction.subject,))
                scene_s.append(report.seconds)
                cpu_s.append(cpu_model + time.process_time() - cpu)
                errors += footprint_errors(world, scene, exclude=(instruction.subject,))
                if collision_checks:
                    found = collision_agreement(world, arm, planning, np.random.default_rng(seed), collision_checks)
                    agreement[0] += found.checks
                    agreement[1] += found.false_collisions
                    agreement[2] += found.missed_collisions
            finally:
                planning.close()
        finally:
            world.close()
    total = np.array(model_s) + np.array(scene_s)
    outside = np.array([e.max_outside for e in errors])
    seen_outside = np.array([e.seen_max_outside for e in errors])
    return {
        "robot": robot, "frames": frames, "resolution": [320, 240],
        "threads": os.cpu_count(), "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "scene_model_ms_median": round(1e3 * float(np.median(model_s)), 2),
        "planning_scene_ms_median": round(1e3 * float(np.median(scene_s)), 2),
        "model_and_planning_scene_ms_median": round(1e3 * float(np.median(total)), 2),
        "model_and_planning_scene_cpu_ms_median": round(1e3 * float(np.median(cpu_s)), 2),
        "planning_robot_load_ms_median": round(1e3 * float(np.median(robot_s)), 1),
        "footprints": {
            "objects": len(errors),
            "covered_median": round(float(np.median([e.covered for e in errors])), 4) if errors else None,
            "covered_min": round(float(min(e.covered for e in errors)), 4) if errors else None,
            "area_ratio_median": round(float(np.median([e.area_ratio for e in errors])), 3) if errors else None,
            "max_outside_p95_m": round(float(np.percentile(outside, 95)), 4) if errors else None,
            "max_outside_max_m": round(float(outside.max()), 4) if errors else None,
            "seen_only_max_outside_p95_m": round(float(np.percentile(seen_outside, 95)), 4) if errors else None,
            "seen_only_max_outside_max_m": round(float(seen_outside.max()), 4) if errors else None,
        },
        "collisions": None if not collision_checks else {
            "checks": agreement[0], "false_collisions": agreement[1], "missed_collisions": agreement[2]},
    }
