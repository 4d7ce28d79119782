"""One instruction, end to end: scene -> camera -> heatmaps -> sampler -> IK/OMPL place -> rating.

    instruction = Parser(load_vocabulary()).parse("place the mug right of the box")
    trial = run_instruction(RunRequest(instruction, default_scene(), "default"))

A scene either names the object the robot holds (`held`, the paper's study: it is handed over)
or leaves it open: a subject that stands in the scene is then picked first (`assistant.motion.pick`,
a grasp chosen from the perceived object), any other is put in the gripper. `run_instruction`
opens a `Workspace` (world and robot) for one instruction; `assistant session` keeps one and calls
the same `carry_out` for each. Candidates are drawn from heatmap x placement mask (free surface, footprint, and the
robot's cached coarse reach map; in a session, those that would leave a nearby object no clear
grasp go last: `neighbour_grasps`), then each is checked exactly for reach and collisions with the
arm's IK, and the arm tries the first `max_attempts` feasible ones until a place succeeds; spots
the arm could not get home from once the object stands there are refused before it moves and
do not count (up to `max_home_refusals` of them).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from assistant.errors import UsageError
from assistant.language.context import SceneContext
from assistant.language.instruction import Instruction
from assistant.motion.place import PlaceOutcome, PlaceSettings, collision_robot, place, place_poses
from assistant.motion.planning_scene import HeldShape, PlanningScene
from assistant.motion.execution import HaltCheck, execute, time_parameterize
from assistant.motion.grasp import grasp_target
from assistant.motion.ik import solve_ik
from assistant.motion.pick import PickSettings, pick
from assistant.motion.planning import MotionStatus, get_collision_fn, plan_joint_motion, world_obstacles
from assistant.motion.hand import HandShape
from assistant.motion.profiles import RobotProfile, get_profile
from assistant.motion.reach import load_reach_map
from assistant.motion.robot import Robot
from assistant.perception.boxes import Box, box_of_mask, boxes_from_segmentation
from assistant.perception.scene_model import CannotSeeError, PerceivedScene
from assistant.pipeline.images import TrialImages, write_trial_images
from assistant.pipeline.neighbour_grasps import free_grasps, keep_grasps_first
from assistant.pipeline.referring import resolve_slots
from assistant.pipeline.scene_knowledge import scene_model
from assistant.pipeline.trial import Trial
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
from assistant.scene.rating import Rating, find_disturbances, rate_placement, with_disturbances
from assistant.stages import Stage, StageLog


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
    reference_id: str | None = None
    """The scene object the reference means, when a question already settled it; None: resolved from the
    camera (`assistant.pipeline.referring`), and words that fit several objects or none stop the run."""
    subject_id: str | None = None
    """The same for a subject picked from the table."""
    keep_neighbours_graspable: bool = False
    """Try first the candidates that leave every graspable object near them a clear grasp (`neighbour_grasps`): a
    session's, which picks objects again; a single run keeps the sampler's order."""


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
    """What an instruction may name in `scene`, by the rules of `held_object_for` and `subject_plan`.

    The reference stands on the table; the subject is the held object, or, when the scene names
    none, any graspable object: one on the table is picked (`subject_plan`), any other handed over.
    The referring words ("the red mug") are listened for only where a type appears more than once.
    """
    on_table = [o.name for o in scene.objects]
    if scene.held is not None:
        subjects = [scene.held]
    else:
        subjects = [name for name, otype in CATALOG.items() if otype.graspable]
    # the words that tell look-alikes apart only where a type appears more than once
    return replace(SceneContext.restricted(subjects, on_table), referring=len(set(on_table)) < len(on_table))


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


def seen_box(world: World, observation: Observation, reference: str, held: str,
             scene: PerceivedScene | None = None) -> Box:
    """The reference's box in the image, from segmentation; a CannotSeeError (exit 8) when it is hidden.

    A reference the scene remembers from an earlier look (hidden now, `perception.fusion`) gets the box of the
    pixels it had then: the attention mask falls where it stands, behind what hides it."""
    kept = scene.objects.get(reference) if scene is not None else None
    if kept is not None and kept.remembered:
        height, width = observation.depth.shape[:2]
        mask = np.zeros(height * width, bool)
        mask[kept.pixels] = True
        box = box_of_mask(mask.reshape(height, width))
        if box is not None:
            return box
    bodies = {name: handle.body for name, handle in world.objects.items() if name != held}
    visible = boxes_from_segmentation(observation.segmentation, bodies)
    if reference not in visible:
        raise CannotSeeError(reference)
    return visible[reference][0]


class Workspace:
    """One world with the robot standing in it, kept across instructions (`assistant session`) or for one
    (`assistant run`), with the perceived planning scene it keeps up to date. Close it when done."""

    def __init__(self, spec: SceneSpec, label: str, robot: str = "panda", gui: bool = False) -> None:
        check_robot_clearance(spec, label)
        self.spec = spec
        self.label = label
        self.profile = get_profile(robot)
        self.world = spec.build(gui=gui)
        try:
            self.robot = Robot(self.world, self.profile)
        except BaseException:
            self.world.close()
            raise
        self._planning: PlanningScene | None = None
        self._hand: HandShape | None = None
        self.placed_with: dict[str, np.ndarray] = {}
        """The arm's configuration that last put each object down: a pick of it starts its IK there."""

    def planning(self, scene: PerceivedScene) -> PlanningScene:
        """The planning scene brought up to `scene`, holding an exact copy of the held object.

        One scene is kept (its client and robot copy); each call replaces the held copy and the
        perceived obstacles, which is what building it anew gave, without loading the robot again."""
        held = self.robot.held.name if self.robot.held is not None else None
        shape = HeldShape(held, self.world.objects[held].otype) if held is not None else None
        if self._planning is None:
            self._planning = PlanningScene(self.profile, shape)
        else:
            self._planning.hold(shape)
        self._planning.sync(self.robot.configuration())
        self._planning.update(scene, exclude=(held,) if held else ())
        return self._planning

    def hand_shape(self) -> HandShape:
        """The robot's hand body above its fingers (`HandShape`), measured once, on a collision robot of its own (the
        physics robot may be holding an object)."""
        if self._hand is None:
            with PlanningScene(self.profile) as planning:
                self._hand = HandShape.of(planning.robot)
        return self._hand

    def on_table(self) -> list[str]:
        """The objects in the scene, the held one left out."""
        held = self.robot.held.name if self.robot.held is not None else None
        return [name for name in self.world.objects if name != held]

    def close(self) -> None:
        if self._planning is not None:
            self._planning.close()
            self._planning = None
        self.world.close()

    def __enter__(self) -> "Workspace":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def subject_plan(instruction: Instruction, workspace: Workspace) -> str:
    """How the subject reaches the gripper: "held" (it is there), "pick" (it stands in the scene) or
    "hand_over" (it is handed to the robot); a SceneMismatchError saying why none fits."""
    on_table = workspace.on_table()
    robot = workspace.robot
    kinds = {workspace.world.objects[name].otype.name for name in on_table}  # "mug" for "mug_1" and "mug_2"
    if instruction.reference not in kinds:
        raise SceneMismatchError(f"there is no {instruction.reference} on the table; the table has: {', '.join(on_table)}")
    if robot.held is not None:
        held = workspace.world.objects[robot.held.name].otype.name
        if held != instruction.subject:
            raise SceneMismatchError(f"the robot holds the {held}, not the {instruction.subject}; "
                                     f"say \"place the {held} ...\"")
        return "held"
    if instruction.subject in kinds:
        return "pick"
    if instruction.subject not in CATALOG or not CATALOG[instruction.subject].graspable:
        graspable = ", ".join(sorted(n for n in CATALOG if CATALOG[n].graspable and n not in on_table))
        raise SceneMismatchError(f"the gripper cannot hold the {instruction.subject}; it can hold: {graspable}")
    return "hand_over"


def hand_over(world: World, robot: Robot, subject: str) -> None:
    """Put `subject` into the gripper at the robot's current pose (the study's start: it is handed over)."""
    tcp = robot.world_T_tcp()[:3, 3]
    world.add_object(subject, (float(tcp[0]), float(tcp[1])), bottom_z=float(tcp[2]) + 0.05)
    robot.hold(subject)


def run_instruction(request: RunRequest) -> Trial:
    """Carry out one instruction in a fresh world and return its record; expected failures raise typed errors.

    The scene's `held` object starts in the gripper (`scene.held` must be the subject); a subject that
    stands in the scene is picked (`carry_out`); any other is handed over.
    """
    check_robot_clearance(request.scene, request.scene_label)
    if request.scene.held is not None:
        held_object_for(request.instruction, request.scene)  # the scene's rules, with their messages
    with Workspace(request.scene, request.scene_label, request.robot, request.gui) as workspace:
        if request.scene.held is not None:
            hand_over(workspace.world, workspace.robot, request.scene.held)
        return carry_out(workspace, request)


@dataclass(frozen=True)
class View:
    """One look at the scene: the rendered frame (the rater's), what the sensor gave, and the scene model."""

    truth: Observation
    observation: Observation
    scene: PerceivedScene


def look(workspace: Workspace, request: RunRequest) -> View:
    """Render the workspace's camera, sense through the sensor model and build the scene model."""
    world = workspace.world
    truth = world.render(workspace.spec.viewpoint)  # the rater's; the assistant perceives `observation`
    observation = sense(truth, request.sensor, request.seed, specular_bodies(world))
    scene = scene_model(world, observation, request.scene_knowledge, own_segments=(workspace.robot.body,))
    return View(truth, observation, scene)


def carry_out(workspace: Workspace, request: RunRequest, provider: HeatmapProvider | None = None,
              view: View | None = None, halt: HaltCheck | None = None) -> Trial:
    """Carry out one instruction in `workspace` (its world persists) and return its record.

    Each stage is timed into the record (`assistant.stages.Stage`): scene, perception, heatmaps,
    sampling, planning_scene (perceived knowledge only), for a subject on the table the pick's
    stages (`assistant.motion.pick`: a grasp from the perceived object, approach, close, lift, the
    grasp felt), reach (the exact check up to the first feasible candidate), then for each
    candidate tried the place's own stages (`assistant.motion.place`) and, when another one is
    needed, reach again; finally rating and, when other objects were knocked about, disturbance.
    `provider`: the heatmaps to use (a session keeps one loaded), else made from `request.heatmaps`.
    `view`: a look taken since the scene last changed (a session looks when a step ends), else one now.
    `halt`: polled while the arm moves (a session's barge-in); once set, the moving stage ends `halted`,
    the arm holds where it was, nothing more is tried (no other candidate, no way home) and the trial's
    status is "halted": an object in the hand stays there.
    """
    instruction = request.instruction
    world, robot, profile = workspace.world, workspace.robot, workspace.profile
    log = StageLog()
    notes: list[str] = []
    with log.timed(Stage.SCENE):
        how = subject_plan(instruction, workspace)
        subject = instruction.subject
        if how == "hand_over":
            hand_over(world, robot, subject)
        before = {name: world.pose(name) for name in world.objects if name != subject}

    with log.timed(Stage.PERCEPTION):
        view = view if view is not None else look(workspace, request)
        truth, observation, scene = view.truth, view.observation, view.scene
        # which mug: object ids from the words and the camera, or a question (exit 8) before the arm moves
        subject, reference = resolve_slots(instruction, scene, observation, held=robot.held.name if robot.held else None,
                                           pick=how == "pick", reference_id=request.reference_id,
                                           subject_id=request.subject_id)
        before.pop(subject, None)
        for slot, meant in (("subject", subject), ("reference", reference)):
            if meant != getattr(instruction, slot):
                notes.append(f"{instruction.described(slot).phrase()}: {meant}")
        instruction = replace(instruction, subject=subject, reference=reference)
        scene.require(instruction.reference)  # "I cannot see the box from here" (exit 8), before the arm moves
        reference_box = seen_box(world, observation, instruction.reference, subject, scene)
        grasp = None
        if how == "pick":  # from the camera: "I cannot see the can", "the box is too big to grasp"
            otype = world.objects[subject].otype
            grasp = grasp_target(scene.require(subject), otype.shape, profile, scene.plane, graspable=otype.graspable,
                                 neighbours=scene.obstacles(exclude=(subject,)))
    if request.scene_knowledge == "oracle":
        notes.append("scene knowledge: oracle (the simulator's exact geometry, an upper bound)")

    with log.timed(Stage.HEATMAPS):
        if provider is None:
            provider, provider_notes = make_provider(request.heatmaps, world, request.spatial_weights)
            notes.extend(provider_notes)
        heatmaps = provider.predict(observation, instruction.reference, reference_box)

    with log.timed(Stage.SAMPLING):
        reach = load_reach_map(robot.kinematics, notes)
        try:
            candidates, mask = draw_placements(scene, heatmaps.of(instruction.relation), instruction.reference,
                                               instruction.relation, held_radius(world.objects[subject].extents),
                                               subject, reach, np.random.default_rng(request.seed),
                                               request.sampler)
        except NoPlacementError as error:
            raise NoPlacementError(f"no place {_phrase(instruction)}: {error}") from None
        if request.keep_neighbours_graspable:
            shapes = {name: handle.otype.shape for name, handle in world.objects.items() if handle.otype.graspable}
            hand = workspace.hand_shape()
            extents = world.objects[subject].extents
            grasps = free_grasps(scene, subject, shapes, profile, hand)
            candidates = keep_grasps_first(candidates, grasps, held_radius(extents), float(extents[2]), hand)

    planning: PlanningScene | None = None
    if request.scene_knowledge == "perceived":
        with log.timed(Stage.PLANNING_SCENE):
            planning = workspace.planning(scene)

    def record(outcome_status: str, rating: Rating | None, chosen: PlacementCandidate | None, tries: int,
               final_position=None) -> Trial:
        return Trial(
            instruction=request.instruction, robot=profile.name, heatmaps=heatmaps.source, scene=request.scene_label,
            pixel=chosen.pixel if chosen else None, target=chosen.point if chosen else None, attempts=tries,
            stages=log.outcomes, rating=rating, status=outcome_status, transcript=request.transcript,
            final_position=final_position, notes=tuple(notes), sensor=request.sensor.to_json(),
            scene_knowledge=request.scene_knowledge,
        )

    if not clear_start(robot, planning, log, halt):
        return record(MotionStatus.HALTED.value, None, None, 0)
    if grasp is not None:
        hint = workspace.placed_with.get(subject)
        picked = pick(robot, grasp, PickSettings(), planning, halt, hints=() if hint is None else (hint,))
        log.extend(picked.stages)
        if not picked.success:
            if picked.moved and not picked.halted:
                go_home(robot, planning, log, halt=halt)
            return record(picked.status, None, None, 0)
        if planning is not None:
            planning = workspace.planning(scene)  # the picked object is a held copy now, no obstacle
    try:
        outcome, chosen, tries = _try_candidates(request, log, world, robot, subject, candidates, planning, halt)
        if outcome.success and outcome.configuration is not None:
            workspace.placed_with[subject] = outcome.configuration
    except NothingReachableError:
        if grasp is not None:  # picked, and nowhere to put it: home with it rather than hover over the table
            go_home(robot, planning, log, halt=halt)
        raise

    with log.timed(Stage.RATING):
        rating = _rate(world, truth, instruction, subject)
        disturbed = find_disturbances(before, {name: world.pose(name) for name in before},
                                      {name: world.geometry(name).z_min for name in before},
                                      frozenset(n for n in before if world.objects[n].otype.shape == "sphere"))
        rating = with_disturbances(rating, disturbed)
    if disturbed:  # recorded as a stage of its own, so that the record names what was knocked about
        with log.timed(Stage.DISTURBANCE) as stage:
            stage.report(DISTURBED, "; ".join(d.describe() for d in disturbed))

    if not outcome.success:
        rating, status = _failed_rating(rating), outcome.status.value
    else:
        status = DISTURBED if disturbed else "ok" if rating.success else "wrong_relation"
    trial = record(status, rating, chosen, tries, outcome.final_position)
    if request.out is not None:
        after = world.render(workspace.spec.viewpoint)
        write_trial_images(request.out, TrialImages(observation.rgb, heatmaps.of(instruction.relation),
                                                    mask.allowed, chosen.pixel, [c.pixel for c in candidates],
                                                    after.rgb), trial)
    return trial


CLEAR_HEIGHTS = (0.02, 0.04, 0.06, 0.08, 0.10, 0.15)
"""How far straight up `clear_start` looks for a configuration outside the margins, metres."""


def clear_start(robot: Robot, planning: PlanningScene | None, log: StageLog, halt: HaltCheck | None = None,
                settings: PlaceSettings = PlaceSettings()) -> bool:
    """Move the hand straight up out of the clearance margins when the arm stands within them; False: halted.

    A halt (barge-in) can leave the hand around an object or a held one just above the table, where
    the planners refuse to start ("the start configuration is in collision"). The hand then goes up,
    its orientation kept, to the first of `CLEAR_HEIGHTS` that is clear (checked as the place checks),
    recorded as the `clear` stage. Nothing moves when the arm is clear, or when no height is.
    """
    checker = collision_robot(robot, planning)
    start = robot.configuration()
    up = None
    with checker.saved_state():
        collision = get_collision_fn(checker, world_obstacles(checker), margin=settings.margin,
                                     held_margin=settings.held_margin)
        if not collision(start):
            return True
        tcp = robot.world_T_tcp()
        for height in CLEAR_HEIGHTS:
            pose = tcp.copy()
            pose[2, 3] += height
            solution = solve_ik(robot.kinematics, pose, seeds=[start], settings=settings.ik)
            if solution.success and not collision(solution.q):
                up = solution.q
                break
    if up is None:  # the planner says why it cannot start
        return True
    with log.timed(Stage.CLEAR) as stage:
        result = execute(robot, time_parameterize(np.stack([start, up]), PickSettings().speed), halt=halt)
        stage.report(result.status, result.message or f"{height * 100:.0f} cm up")
    return not result.halted


def go_home(robot: Robot, planning: PlanningScene | None, log: StageLog, settings: PlaceSettings = PlaceSettings(),
            halt: HaltCheck | None = None) -> None:
    """Plan and drive the arm home (after a pick that failed on the way), recorded as plan_home and home."""
    checker = collision_robot(robot, planning)
    with log.timed(Stage.PLAN_HOME) as stage:
        with checker.saved_state():
            collision = get_collision_fn(checker, world_obstacles(checker), margin=settings.margin)
            plan = plan_joint_motion(robot.configuration(), robot.kinematics.home, lower=robot.kinematics.lower,
                                     upper=robot.kinematics.upper, collision_fn=collision, planner=settings.planner,
                                     timeout=settings.plan_timeout, resolution=settings.resolution)
        stage.report(plan.status, plan.message)
    if plan.ok:
        with log.timed(Stage.HOME) as stage:
            result = execute(robot, time_parameterize(plan.path, robot.profile.max_joint_speed), halt=halt)
            stage.report(result.status, result.message)


def _try_candidates(request: RunRequest, log: StageLog, world: World, robot: Robot, subject: str,
                    candidates: list[PlacementCandidate], planning: PlanningScene | None,
                    halt: HaltCheck | None = None) -> tuple[PlaceOutcome, PlacementCandidate, int]:
    """Place at the feasible candidates in draw order until one succeeds or the budgets are spent.

    Returns the last place's outcome, its candidate and how many candidates were tried. A place
    refused for the way home (nothing moved) counts against `max_home_refusals`, any other failed
    one against `max_attempts`; the object leaving the gripper, or a halt, ends the run.
    """
    settings = PlaceSettings()
    feasible = _feasible(robot, candidates, settings, planning)
    with log.timed(Stage.REACH):
        candidate = next(feasible, None)
    if candidate is None:
        raise NothingReachableError(f"no place {_phrase(request.instruction)} that the {robot.profile.name} can "
                                    f"reach without collisions ({len(candidates)} candidates checked)")
    attempts = tries = refusals = 0
    while True:
        tries += 1
        outcome = place(world, robot, subject, candidate.point, settings=settings, planning=planning, halt=halt)
        log.extend(outcome.stages)
        if outcome.success or robot.held is None or outcome.status is MotionStatus.HALTED:  # done, let go, or halted
            return outcome, candidate, tries
        if outcome.refused_for_the_way_home:  # nothing moved: another spot costs only planning time
            refusals += 1
            if refusals >= request.max_home_refusals:
                return outcome, candidate, tries
        else:
            attempts += 1
            if attempts >= request.max_attempts:
                return outcome, candidate, tries
        with log.timed(Stage.REACH):  # the exact check of the candidates up to the next feasible one
            following = next(feasible, None)
        if following is None:
            return outcome, candidate, tries
        candidate = following


def _rate(world: World, truth: Observation, instruction: Instruction, subject: str) -> Rating:
    """The simulated rater's verdict on where the subject rests, from the rendering camera's point of view."""
    viewer = ViewerFrame.from_camera_pose(truth.world_T_camera)
    verdict = judge(world.geometry(subject), world.geometry(instruction.reference), viewer)
    _, rotation = world.pose(subject)
    return rate_placement(verdict, instruction.relation, float(rotation[2, 2]), world.geometry(subject).z_min)


def _phrase(instruction: Instruction) -> str:
    return f"{instruction.relation.phrase} the {instruction.reference}"


BRANCH_CANDIDATES = 8
"""The most likely candidates searched in the arm's other IK branches at the usual release height
(each search tries several branches and yaws, seconds where all collide): past them, a candidate
goes on to the higher-release pass."""


def _feasible(robot: Robot, candidates: list[PlacementCandidate], settings: PlaceSettings,
              planning: PlanningScene | None = None) -> Iterator[PlacementCandidate]:
    """The candidates with collision-free place and approach poses (checked as asked for), cheapest release first.

    In draw order, first those the arm releases at the usual height in its current IK branch,
    then those it releases there in another branch (`PlaceSettings.try_branches`: slower to find),
    then those that need a higher release (`PlaceSettings.drop_heights`: the hand would hit
    something lower down). A higher release drops the object: into a deep container that is what
    a person does, but an object dropped on the table beside a neighbour can land tilted; a spot
    the hand reaches down to is the better one. `place` finds the same release for the candidate.
    Collisions are checked in `planning` when given (perceived knowledge), else in the physics world.
    """
    checker = collision_robot(robot, planning)
    obstacles = world_obstacles(checker)
    usual = replace(settings, drop_heights=settings.drop_heights[:1])
    passes = [(replace(usual, try_branches=False), None)]  # (settings, how many candidates it searches)
    if settings.try_branches:
        passes.append((usual, BRANCH_CANDIDATES))
    if len(settings.drop_heights) > 1:
        passes.append((replace(settings, drop_heights=settings.drop_heights[1:]), None))
    remaining = list(candidates)
    for step, limit in passes:
        left = []
        searched = remaining[:limit]
        for candidate in searched:
            with checker.saved_state():
                poses, _, _ = place_poses(checker, np.asarray(candidate.point), None, step, obstacles)
            if poses is not None:
                yield candidate
            else:
                left.append(candidate)
        remaining = left + remaining[len(searched):]  # those not searched in other branches go on, in draw order


def _failed_rating(rating):
    """A place the arm could not finish is a failure whatever the oracle says about where it ended."""
    return replace(rating, success=False, likert=1)

