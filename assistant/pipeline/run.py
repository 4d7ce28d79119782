"""One instruction, end to end: scene -> camera -> heatmaps -> sampler -> IK/OMPL place -> rating.

    instruction = Parser(load_vocabulary()).parse("place the mug right of the box")
    trial = run_instruction(RunRequest(instruction, default_scene(), "default"))

The subject starts in the gripper, as in the paper's study. A scene either names the object the
robot holds (`held`) or leaves it open, in which case the instruction's subject is put in the
gripper. Candidates are drawn from heatmap x placement mask (free surface, footprint, and the
robot's cached coarse reach map), then each is checked exactly for reach and collisions with the
arm's IK, and the arm tries the first `max_attempts` feasible ones until a place succeeds; spots
the arm could not get home from once the object stands there are refused before it moves and
do not count (up to `max_home_refusals` of them).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from assistant.errors import UsageError
from assistant.language.context import SceneContext
from assistant.language.instruction import Instruction
from assistant.motion.place import PlaceSettings, collision_robot, place, place_poses
from assistant.motion.planning_scene import HeldShape, PlanningScene
from assistant.motion.planning import MotionStatus, world_obstacles
from assistant.motion.profiles import RobotProfile, get_profile
from assistant.motion.reach import load_reach_map
from assistant.motion.robot import Robot
from assistant.perception.boxes import Box, boxes_from_segmentation
from assistant.perception.scene_model import CannotSeeError, PerceivedScene
from assistant.pipeline.images import TrialImages, write_trial_images
from assistant.pipeline.scene_knowledge import scene_model
from assistant.pipeline.trial import StageTiming, Trial
from assistant.placement.heatmaps import HeatmapProvider, OracleHeatmaps, UniformHeatmaps
from assistant.placement.sampler import (
    NoPlacementError,
    PlacementCandidate,
    SamplerSettings,
    draw_placements,
    held_radius,
)
from assistant.scene.camera import Observation
from assistant.scene.catalog import CATALOG
from assistant.scene.relations import ViewerFrame, judge
from assistant.scene.scene_file import SceneSpec, check_robot_clearance, parse_scene
from assistant.scene.sensing import SensorSettings, sense, specular_bodies
from assistant.scene.world import World
from assistant.scene.rating import find_disturbances, rate_placement, with_disturbances


class SceneMismatchError(UsageError):
    """The instruction names objects the scene does not have, or the robot holds something else."""

    exit_code = 8


class NothingReachableError(NoPlacementError):
    """Candidates exist, but the arm can reach none of them."""


HEATMAP_CHOICES = ("auto", "model", "oracle", "uniform")
DISTURBED = "disturbed"
"""Trial status (and the "disturbance" stage's) when the place knocked another object about."""


@dataclass(frozen=True)
class RunRequest:
    instruction: Instruction
    scene: SceneSpec
    scene_label: str
    robot: str = "panda"
    heatmaps: str = "auto"
    spatial_weights: Path | None = None
    """Spatial-RelNet weights for "model"/"auto" (None: the shipped ones)."""
    seed: int = 0
    out: Path | None = None
    transcript: str | None = None
    gui: bool = False
    """Show the simulation in PyBullet's window (needs a display)."""
    max_attempts: int = 4
    """Feasible candidates the arm actually tries before giving up."""
    max_home_refusals: int = 8
    """Feasible candidates refused, besides, because the arm could not get home past the placed
    object (`check_home`: nothing moved, so they do not count as attempts)."""
    sampler: SamplerSettings = SamplerSettings()
    """How candidates are drawn from the map (`assistant.placement.sampler`)."""
    sensor: SensorSettings = SensorSettings()
    """The sensor model the assistant perceives through (`assistant.scene.sensing`), seeded by `seed`."""
    scene_knowledge: str = "perceived"
    """Where the decisions' scene model comes from: the camera ("perceived") or the simulator's exact
    geometry ("oracle", an upper bound); see `assistant.pipeline.scene_knowledge`."""


def default_scene() -> SceneSpec:
    """The scene `assistant run` uses when given neither --scene nor --seed."""
    text = resources.files("assistant.scene").joinpath("scenes/default.json").read_text()
    return parse_scene(json.loads(text), where="default scene")


def held_object_for(instruction: Instruction, scene: SceneSpec) -> str:
    """The object the robot holds for this instruction, or a SceneMismatchError saying why none fits."""
    on_table = [o.name for o in scene.objects]
    if instruction.reference not in on_table:
        raise SceneMismatchError(f"there is no {instruction.reference} on the table; the table has: {', '.join(on_table)}")
    if scene.held is not None:
        if scene.held != instruction.subject:
            raise SceneMismatchError(f"the robot holds the {scene.held}, not the {instruction.subject}; "
                                     f"say \"place the {scene.held} ...\"")
        return scene.held
    if instruction.subject in on_table:
        raise SceneMismatchError(f"the {instruction.subject} stands on the table; the robot places the object in its "
                                 "gripper: name an object that is not on the table")
    if not CATALOG[instruction.subject].graspable:
        graspable = ", ".join(sorted(n for n in CATALOG if CATALOG[n].graspable and n not in on_table))
        raise SceneMismatchError(f"the gripper cannot hold the {instruction.subject}; it can hold: {graspable}")
    return instruction.subject


def listening_context(scene: SceneSpec) -> SceneContext:
    """What an instruction may name in `scene`, by the rules of `held_object_for`.

    The reference stands on the table; the subject is the held object, or, when the scene names
    none, any graspable object that is not on the table.
    """
    on_table = [o.name for o in scene.objects]
    if scene.held is not None:
        subjects = [scene.held]
    else:
        subjects = [name for name, otype in CATALOG.items() if otype.graspable and name not in on_table]
    return SceneContext.restricted(subjects, on_table)


def make_provider(kind: str, world: World, weights: Path | None = None) -> tuple[HeatmapProvider, list[str]]:
    """The heatmap provider for --heatmaps, with notes for the user.

    "model" is Spatial-RelNet (the shipped weights, or `weights`); "oracle" the relation oracle's
    dense map (knows the 3-D scene: an upper bound); "uniform" a flat map (what the sampler does
    without a map); "auto" is the model when its weights load, else the oracle, and says so. The
    fallback is only for the shipped weights: weights the user named must load, or the run stops
    (a mistyped path would otherwise be a run on the oracle that looks like one on the model).
    """
    if kind not in HEATMAP_CHOICES:
        raise UsageError(f"--heatmaps {kind!r}: choose one of {', '.join(HEATMAP_CHOICES)}")
    if kind == "oracle":
        return OracleHeatmaps(world), []
    if kind == "uniform":
        return UniformHeatmaps(), []
    from assistant.placement.spatial_heatmaps import SpatialRelNetHeatmaps

    try:
        return SpatialRelNetHeatmaps(weights), []
    except UsageError as error:
        if kind == "model" or weights is not None:
            raise
        return OracleHeatmaps(world), [f"Spatial-RelNet weights unusable ({error}): using the oracle's heatmaps"]


def check_named_weights(kind: str, weights: Path | None) -> None:
    """Load the Spatial-RelNet weights the user named (`--spatial-weights`) before any work; a UsageError if they
    do not exist or do not load. Nothing to do for the shipped ones or for maps that use no weights (loads are
    cached per path, so the run itself does not load them again)."""
    if weights is None or kind not in ("auto", "model"):
        return
    from assistant.placement.spatial_heatmaps import SpatialRelNetHeatmaps

    if Path(weights).is_dir():
        raise UsageError(f"--spatial-weights {weights} is a folder; give the weights file in it (e.g. "
                         f"{Path(weights) / 'last.pt'})")
    try:
        SpatialRelNetHeatmaps(weights)
    except UsageError as error:  # torch's reasons run to pages: the first line says it
        reason = str(error).strip().splitlines()[0]
        if "is not a readable checkpoint (" in reason:  # keep torch's exception type, not its advice
            reason = reason[:reason.index(":", reason.index("checkpoint ("))] + "); give a file written by " \
                "`assistant export spatial` (or `assistant train spatial`)"
        raise UsageError(f"--spatial-weights: {reason[:300]}{'...' if len(reason) > 300 else ''}") from None


def robot_holding(world: World, profile: RobotProfile, subject: str) -> Robot:
    """The robot at home with `subject` in its gripper: the study's start (the subject is handed over)."""
    robot = Robot(world, profile)
    tcp = robot.world_T_tcp()[:3, 3]
    world.add_object(subject, (float(tcp[0]), float(tcp[1])), bottom_z=float(tcp[2]) + 0.05)
    robot.hold(subject)
    return robot


def seen_box(world: World, observation: Observation, reference: str, held: str) -> Box:
    """The reference's box in the image, from segmentation; a CannotSeeError (exit 8) when it is hidden."""
    bodies = {name: handle.body for name, handle in world.objects.items() if name != held}
    visible = boxes_from_segmentation(observation.segmentation, bodies)
    if reference not in visible:
        raise CannotSeeError(reference)
    return visible[reference][0]


def planning_scene_for(robot: Robot, scene: PerceivedScene, held: str) -> PlanningScene:
    """The perceived planning scene: the robot's copy holding an exact copy of `held`, the rest from `scene`."""
    planning = PlanningScene(robot.profile, HeldShape(held, robot.world.objects[held].otype))
    try:
        planning.update(scene, exclude=(held,))
    except BaseException:
        planning.close()
        raise
    return planning


def run_instruction(request: RunRequest) -> Trial:
    """Carry out one instruction in a fresh world; expected failures raise typed errors."""
    instruction = request.instruction
    stages: list[StageTiming] = []
    clock = time.perf_counter()

    def stage(name: str, status: str = "ok", message: str = "") -> None:
        nonlocal clock
        now = time.perf_counter()
        stages.append(StageTiming(name, status, now - clock, message))
        clock = now

    check_robot_clearance(request.scene, request.scene_label)
    subject = held_object_for(instruction, request.scene)
    profile = get_profile(request.robot)
    world = request.scene.build(gui=request.gui)
    planning: PlanningScene | None = None
    notes: list[str] = []
    try:
        before = {name: world.pose(name) for name in world.objects}  # settled, before the robot is set up
        robot = robot_holding(world, profile, subject)
        stage("scene")

        truth = world.render(request.scene.viewpoint)  # the rater's; the assistant perceives `observation`
        observation = sense(truth, request.sensor, request.seed, specular_bodies(world))
        scene = scene_model(world, observation, request.scene_knowledge, own_segments=(robot.body,))
        scene.require(instruction.reference)  # "I cannot see the box from here" (exit 8), before the arm moves
        reference_box = seen_box(world, observation, instruction.reference, subject)
        stage("perception")
        if request.scene_knowledge == "oracle":
            notes.append("scene knowledge: oracle (the simulator's exact geometry, an upper bound)")

        provider, provider_notes = make_provider(request.heatmaps, world, request.spatial_weights)
        notes.extend(provider_notes)
        heatmaps = provider.predict(observation, instruction.reference, reference_box)
        stage("heatmaps")

        reach = load_reach_map(robot.kinematics, notes)
        rng = np.random.default_rng(request.seed)
        try:
            candidates, mask = draw_placements(scene, heatmaps.of(instruction.relation), instruction.reference,
                                               instruction.relation, held_radius(world.objects[subject].extents),
                                               subject, reach, rng, request.sampler)
        except NoPlacementError as error:
            raise NoPlacementError(f"no place {_phrase(instruction)}: {error}") from None
        stage("sampling")

        settings = PlaceSettings()
        if request.scene_knowledge == "perceived":
            planning = planning_scene_for(robot, scene, subject)
            stage("planning_scene")
        feasible = _feasible(robot, candidates, settings, planning)
        first = next(feasible, None)
        if first is None:
            stage("reach", MotionStatus.OUT_OF_REACH.value, "no drawn candidate is reachable without collision")
            raise NothingReachableError(f"no place {_phrase(instruction)} that the {profile.name} can reach without "
                                        f"collisions ({len(candidates)} candidates checked)")
        stage("reach")

        outcome = None
        attempts = tries = refusals = 0
        chosen: PlacementCandidate | None = None
        candidate: PlacementCandidate | None = first
        while candidate is not None:
            tries += 1
            chosen = candidate
            outcome = place(world, robot, subject, candidate.point, settings=settings, planning=planning)
            for s in outcome.stages:
                stages.append(StageTiming(s.stage, s.status.value, s.seconds, s.message))
            clock = time.perf_counter()
            if outcome.success or robot.held is None:  # done, or the object has left the gripper
                break
            if outcome.refused_for_the_way_home:  # nothing moved: another spot costs only planning time
                refusals += 1
                if refusals >= request.max_home_refusals:
                    break
            else:
                attempts += 1
                if attempts >= request.max_attempts:
                    break
            candidate = next(feasible, None)
            stage("reach")  # the exact check of the candidates up to the next feasible one
        assert outcome is not None and chosen is not None

        viewer = ViewerFrame.from_camera_pose(truth.world_T_camera)
        verdict = judge(world.geometry(subject), world.geometry(instruction.reference), viewer)
        _, rotation = world.pose(subject)
        rating = rate_placement(verdict, instruction.relation, float(rotation[2, 2]), world.geometry(subject).z_min)
        stage("rating")
        disturbed = find_disturbances(before, {name: world.pose(name) for name in before},
                                      {name: world.geometry(name).z_min for name in before},
                                      frozenset(n for n in before if world.objects[n].otype.shape == "sphere"))
        rating = with_disturbances(rating, disturbed)
        if disturbed:
            stage("disturbance", DISTURBED, "; ".join(d.describe() for d in disturbed))

        if not outcome.success:
            rating, status = _failed_rating(rating), outcome.status.value
        else:
            status = DISTURBED if disturbed else "ok" if rating.success else "wrong_relation"
        trial = Trial(
            instruction=instruction, robot=profile.name, heatmaps=heatmaps.source, scene=request.scene_label,
            pixel=chosen.pixel, target=chosen.point, attempts=tries, stages=tuple(stages),
            rating=rating, status=status, transcript=request.transcript,
            final_position=outcome.final_position, notes=tuple(notes), sensor=request.sensor.to_json(),
            scene_knowledge=request.scene_knowledge,
        )
        if request.out is not None:
            after = world.render(request.scene.viewpoint)
            write_trial_images(request.out, TrialImages(observation.rgb, heatmaps.of(instruction.relation),
                                                        mask.allowed, chosen.pixel, [c.pixel for c in candidates],
                                                        after.rgb), trial)
        return trial
    finally:
        if planning is not None:
            planning.close()
        world.close()


def _phrase(instruction: Instruction) -> str:
    return f"{instruction.relation.phrase} the {instruction.reference}"


def _feasible(robot: Robot, candidates: list[PlacementCandidate], settings: PlaceSettings,
              planning: PlanningScene | None = None) -> Iterator[PlacementCandidate]:
    """The candidates, in draw order, with collision-free place and approach poses (checked as asked for).

    Collisions are checked in `planning` when given (perceived knowledge), else in the physics world.
    """
    checker = collision_robot(robot, planning)
    obstacles = world_obstacles(checker)
    for candidate in candidates:
        with checker.saved_state():
            poses, _, _ = place_poses(checker, np.asarray(candidate.point), None, settings, obstacles)
        if poses is not None:
            yield candidate


def _failed_rating(rating):
    """A place the arm could not finish is a failure whatever the oracle says about where it ended."""
    return replace(rating, success=False, likert=1)

