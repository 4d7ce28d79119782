"""Dataset generation: scenes in parallel (local processes or Ray tasks), resumable, deterministic per seed.

Scene i of a split draws all its randomness from `numpy.random.default_rng([seed, split, i])`,
so its content does not depend on which worker made it, in what order, or whether the run was
interrupted and resumed. A scene counts as done once `scenes/<i>.json` exists; it is written
last and atomically, after every image, depth, segmentation and annotation file of the scene.
Each scene is one item of an `assistant.executors.Executor` (a local pool of `workers`, or Ray
tasks writing into the same folder on shared storage); a scene found done when its item starts
(a retry after the first attempt finished) is not made again.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from assistant.dataset.format import (
    DEPTH_SCALE, SEGMENTATION_TABLE, SPLITS, ImageRecord, Manifest, ObjectRecord, PairRecord, read_manifest,
    write_json_atomic, write_png_atomic,
)
from assistant.errors import DatasetError, UsageError
from assistant.executors import Executor, LocalExecutor
from assistant.dataset.ground_truth import annotate_image
from assistant.locks import LOCK_NAME, folder_lock
from assistant.perception.boxes import boxes_from_segmentation
from assistant.relation import Relation
from assistant.scene.camera import CameraSettings
from assistant.scene.generator import MAX_SIZE_JITTER, GeneratorConfig, SceneGenerator, scene_viewpoints
from assistant.scene.relations import ViewerFrame, judge
from assistant.scene.world import World

SUBFOLDERS = ("scenes", "images", "depth", "segmentation", "annotations", "ground_truth")
MIN_VISIBLE_PIXELS = 30


@dataclass(frozen=True)
class GenerationRequest:
    out: Path
    split: str
    scenes: int
    views: int
    seed: int
    width: int = 320
    height: int = 240
    workers: int = 1
    size_jitter: float = 0.0
    """`GeneratorConfig.size_jitter`: objects drawn at other sizes than the catalog's."""
    random_shapes: float = 0.0
    """`GeneratorConfig.random_shapes`: containers and supports drawn at random sizes and colours."""

    def manifest(self, complete: bool = False, relation_counts: dict[str, int] | None = None) -> Manifest:
        return Manifest(split=self.split, seed=self.seed, scenes=self.scenes, views=self.views, width=self.width,
                        height=self.height, complete=complete, relation_counts=relation_counts,
                        size_jitter=self.size_jitter, random_shapes=self.random_shapes)


@dataclass(frozen=True)
class GenerationReport:
    out: Path
    scenes_total: int
    scenes_made: int
    scenes_resumed: int
    images: int
    seconds: float
    relation_counts: dict[str, int]
    primary_counts: dict[str, int]

    @property
    def scenes_per_second(self) -> float:
        return self.scenes_made / self.seconds if self.seconds > 0 else 0.0

    def to_json(self) -> dict:
        return {"out": str(self.out), "scenes_total": self.scenes_total, "scenes_made": self.scenes_made,
                "scenes_resumed": self.scenes_resumed, "images": self.images, "seconds": round(self.seconds, 2),
                "scenes_per_second": round(self.scenes_per_second, 3), "relation_counts": self.relation_counts,
                "primary_counts": self.primary_counts}


def scene_rng(seed: int, split: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, SPLITS.index(split), index])


MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 32, 2048
"""Image sizes a dataset may have, pixels per side (the renderer fails or runs out of memory beyond)."""


def generate_dataset(request: GenerationRequest, progress: bool = True,
                     executor: Executor | None = None) -> GenerationReport:
    """Generate (or finish) a split in `request.out`, its scenes on `executor` (default: `request.workers` local
    processes)."""
    if request.split not in SPLITS:
        raise UsageError(f"unknown split {request.split!r}; choose one of {', '.join(SPLITS)}")
    if request.scenes < 1 or request.views < 1 or request.workers < 1:
        raise UsageError("--scenes, --views and --workers must be at least 1")
    if not (MIN_IMAGE_SIDE <= request.width <= MAX_IMAGE_SIDE and MIN_IMAGE_SIDE <= request.height <= MAX_IMAGE_SIDE):
        raise UsageError(f"--width {request.width} --height {request.height}: each must lie in "
                         f"{MIN_IMAGE_SIDE}..{MAX_IMAGE_SIDE} pixels (default 320 x 240)")
    if not 0.0 <= request.size_jitter <= MAX_SIZE_JITTER:
        raise UsageError(f"--size-jitter is {request.size_jitter}; give a fraction in 0..{MAX_SIZE_JITTER} (e.g. 0.3)")
    if not 0.0 <= request.random_shapes <= 1.0:
        raise UsageError(f"--random-shapes is {request.random_shapes}; give a probability in 0..1 (e.g. 0.5)")
    if request.random_shapes and request.split == "test":
        raise UsageError("--random-shapes is for training data; the test split keeps its held-out objects as they are")
    out = Path(request.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file; give a folder")
    with folder_lock(out, "dataset generate"):  # a second generation into `out` is refused, not interleaved
        return _generate_locked(request, out, progress, executor or LocalExecutor(request.workers))


def _generate_locked(request: GenerationRequest, out: Path, progress: bool, executor: Executor) -> GenerationReport:
    existing = read_manifest(out) if out.exists() else None
    if existing is None and out.exists() and any(p.name != LOCK_NAME for p in out.iterdir()):
        raise DatasetError(f"{out} is not empty and holds no dataset manifest; give an empty or new folder")
    if existing is not None:
        differing = existing.settings_match(request.manifest())
        if differing:
            detail = ", ".join(f"{name} {getattr(existing, name)!r} (asked {getattr(request, name)!r})" for name in differing)
            raise DatasetError(f"{out} holds a dataset made with other settings: {detail}; "
                               "resume with the same settings or use another --out")
    for sub in SUBFOLDERS:
        (out / sub).mkdir(parents=True, exist_ok=True)
    scenes_total = max(request.scenes, existing.scenes if existing else 0)
    write_json_atomic(out / "manifest.json", request.manifest().to_json() | {"scenes": scenes_total})

    todo = [i for i in range(request.scenes) if not (out / "scenes" / f"{i:06d}.json").exists()]
    resumed = request.scenes - len(todo)
    start = time.perf_counter()
    worker_request = replace(request, out=out.resolve())  # a Ray worker may start in another folder
    jobs = [(worker_request, i) for i in todo]
    bar = tqdm(total=len(todo), desc=f"{request.split} scenes", unit="scene", disable=not progress, smoothing=0.1)
    if executor.name != "local":
        bar.set_postfix_str(executor.describe())
    try:
        for _ in executor.map(_make_scene, jobs):
            bar.update(1)
    finally:
        bar.close()
    seconds = time.perf_counter() - start

    relation_counts, primary_counts, images = count_relations(out)
    write_json_atomic(out / "manifest.json",
                      request.manifest(complete=True, relation_counts=relation_counts).to_json() | {"scenes": scenes_total})
    return GenerationReport(out, scenes_total, len(todo), resumed, images, seconds, relation_counts, primary_counts)


def count_relations(out: Path) -> tuple[dict[str, int], dict[str, int], int]:
    """Holding relations over all recorded pairs, and over primary pairs, across finished images."""
    counts: Counter[str] = Counter()
    primary: Counter[str] = Counter()
    images = 0
    for path in sorted((out / "annotations").glob("*.json")):
        if not (out / "scenes" / f"{path.stem.split('_')[0]}.json").exists():
            continue
        data = json.loads(path.read_text())
        images += 1
        for pair in data["pairs"]:
            counts.update(pair["relations"])
        primary[data["primary"]["relation"]] += 1
    return ({r.value: counts.get(r.value, 0) for r in Relation}, {r.value: primary.get(r.value, 0) for r in Relation}, images)


def _make_scene(state: None, job: tuple[GenerationRequest, int]) -> int:
    """Worker: build scene `index`, render its views, write every file of it, mark it done (once: a scene already
    marked done, by an earlier attempt of a retried item, is left as it is)."""
    request, index = job
    out = Path(request.out)
    if (out / "scenes" / f"{index:06d}.json").exists():
        return index
    rng = scene_rng(request.seed, request.split, index)
    relation = list(Relation)[index % len(Relation)]
    generator = SceneGenerator(GeneratorConfig(held_out=request.split == "test", size_jitter=request.size_jitter,
                                                random_shapes=request.random_shapes))
    generated, world = generator.generate(rng, relation, camera=CameraSettings(request.width, request.height))
    try:
        for view, viewpoint in enumerate(scene_viewpoints(rng, request.views)):
            _write_view(world, generated, index, view, viewpoint, request, rng)
    finally:
        world.close()
    write_json_atomic(out / "scenes" / f"{index:06d}.json", generated.spec.to_json() | {
        "primary": {"subject": generated.subject, "reference": generated.reference, "relation": relation.value},
        "attempts": generated.attempts,
    })
    return index


def _write_view(world: World, generated, index: int, view: int, viewpoint, request: GenerationRequest,
                rng: np.random.Generator) -> None:
    out = Path(request.out)
    image_id = f"{index:06d}_{view}"
    observation = world.render(viewpoint)
    viewer = ViewerFrame.from_camera_pose(observation.world_T_camera)
    bodies = {name: handle.body for name, handle in world.objects.items()}
    visible = boxes_from_segmentation(observation.segmentation, bodies, MIN_VISIBLE_PIXELS)
    names = [name for name in world.objects if name in visible]
    geometries = {name: world.geometry(name) for name in names}

    objects = []
    segmentation = np.zeros(observation.segmentation.shape, np.uint8)
    segmentation[observation.segmentation == world.table] = SEGMENTATION_TABLE
    for k, name in enumerate(names, start=1):
        box, pixels = visible[name]
        position, _ = world.pose(name)
        otype = world.objects[name].otype
        objects.append(ObjectRecord(name, box, pixels, tuple(float(v) for v in position), world.yaw(name),
                                    otype.container, otype.support))
        segmentation[observation.segmentation == bodies[name]] = k
    pairs = []
    for subject in names:
        for reference in names:
            if subject != reference:
                verdict = judge(geometries[subject], geometries[reference], viewer)
                pairs.append(PairRecord(subject, reference, verdict.holding, verdict.scores))

    has_ground_truth = request.split == "test"
    if has_ground_truth:
        references = {
            obj.name: (geometries[obj.name], bodies[obj.name], obj.box.center,
                       float(np.hypot(obj.box.width, obj.box.height) / 2))
            for obj in objects
        }
        truth = annotate_image(observation, references, world.table, viewer, rng)
        truth.save(out / "ground_truth" / f"{image_id}.npz")

    write_png_atomic(out / "images" / f"{image_id}.png", cv2.cvtColor(observation.rgb, cv2.COLOR_RGB2BGR))
    depth = np.clip(np.round(observation.depth / DEPTH_SCALE), 0, 65535).astype(np.uint16)
    write_png_atomic(out / "depth" / f"{image_id}.png", depth)
    write_png_atomic(out / "segmentation" / f"{image_id}.png", segmentation)
    record = ImageRecord(
        image_id=image_id, split=request.split, scene=index, view=view, viewpoint=viewpoint,
        intrinsics=observation.intrinsics, world_T_camera=observation.world_T_camera, tablecloth=world.tablecloth.name,
        objects=tuple(objects), pairs=tuple(pairs),
        primary=(generated.subject, generated.reference, generated.relation), has_ground_truth=has_ground_truth,
    )
    write_json_atomic(out / "annotations" / f"{image_id}.json", record.to_json())


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))
