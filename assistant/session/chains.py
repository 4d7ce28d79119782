"""Chains of instructions in one session, scored as CALVIN scores its chains.

    report = evaluate_chains(chains=10, length=5, robot="panda", condition="text")
    report.success_after    # [fraction of chains whose first k instructions all succeeded, k = 1..length]
    report.average_length   # mean number of instructions done in a row before the first failure

Chain `i` runs in the `i`-th generated scene from seed `first_seed` on (the scene `assistant run
--seed` shows, the subject the generator would hand over left out) in which a first instruction
can be drawn; a scene with none (nothing on it the gripper can take, or nothing of that in the
camera's view: a domino lying in a basket) is no chain task, is skipped and listed in the report.
Its instructions are drawn, one at a time, from what the assistant knows of the table then (the
session's last look, fused with the earlier ones: an object hidden behind one set down in front of
it is remembered, `perception.fusion`; the simulator's truth only rates): a subject the gripper can take (its class is one a hand
lifts, its narrow side fits the open fingers), a reference among the others, a relation that
reference affords (on top: it is a support; inside: a container; the four sides: any) and for
which the table, as the simulator knows it, leaves room (`room_in_truth`: the benchmark draws
tasks that can be done, as the study draws scenes with room for their relation). An
object something was put on or into, or is seen on or in (`holding`), is not picked again (it
carries a load) nor offered for on top or inside again, nor is one taken
as a reference while it stands on or in another; nor is one seen lying in a container with its
top below the rim (`below_a_rim`: a domino in a bowl, where a top-down hand meets the rim). Each instruction goes through a `Session`: the
subject is picked from the table, then placed. The chain ends at its first failure.

Conditions: "text" types each instruction; "speech" synthesizes it with espeak-ng and the
session hears it through the speech recognizer (PocketSphinx with the session's grammar). An
instruction the recognizer is unsure of is asked back ("Did you say ...?"); the simulated user
answers truthfully, "yes" (synthesized with the same voice) when the instruction asked about is the
one it said, else "no", and then the step fails as misheard (`confirmations` counts the questions).

Pick success counts the steps that tried a pick (a grasp pose was found and the arm moved) and
those whose lift check passed; failures are listed by the failing stage's status.
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from assistant.errors import AssistantError
from assistant.executors import Executor, LocalExecutor
from assistant.language.grammar import load_vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.motion.grasp import GraspSettings
from assistant.motion.profiles import get_profile
from assistant.motion.reach import ReachMap, load_reach_map
from assistant.perception.scene_model import PerceivedScene
from assistant.pipeline.run import Workspace, make_provider
from assistant.pipeline.scene_knowledge import scene_model
from assistant.placement.heatmaps import Heatmaps, OracleHeatmaps
from assistant.placement.sampler import held_radius, placement_mask
from assistant.relation import Relation
from assistant.scene.camera import Observation
from assistant.scene.catalog import CATALOG
from assistant.scene.scene_file import SceneSpec
from assistant.session.session import Session, SessionSettings
from assistant.session.sources import Utterance

CONDITIONS = ("text", "speech")
CLEAR_ROOM = 0.5
"""How clearly (the oracle maps' 0..1) the relation must hold somewhere free for an instruction to be drawn: half
way between barely (a spot 20 cm off to the left and front of a teddy bear whose left a tray takes up) and at its
clearest."""
PICK_STAGES = ("grasp_ik", "plan_pregrasp", "pregrasp", "grasp_descend", "close", "grasp_check", "lift", "lift_check")


def pickable(name: str, max_width: float, settings: GraspSettings = GraspSettings()) -> bool:
    """Can the gripper take an object of this class (catalog size: the benchmark's knowledge, not the robot's)?"""
    otype = CATALOG.get(name)
    return otype is not None and otype.graspable and min(otype.size[:2]) <= max_width - settings.clearance - 0.004


def next_instruction(rng: np.random.Generator, names: list[str], loaded: set[str], resting_on: dict[str, str],
                     max_width: float, has_room: Callable[[Instruction], bool] | None = None) -> Instruction | None:
    """One instruction for the table `names` (see the module docstring); None when none can be drawn.

    `has_room`: whether the table, as it truly is, leaves a place for the instruction (`room_in_truth`); drawn
    instructions without one are passed over, the next relation, reference and subject tried in the drawn order.
    """
    subjects = [n for n in names if pickable(n, max_width) and n not in loaded]
    rng.shuffle(subjects)
    for subject in subjects:
        references = [n for n in names if n != subject and n not in resting_on]
        rng.shuffle(references)
        for reference in references:
            otype = CATALOG[reference]
            relations = [Relation.LEFT, Relation.RIGHT, Relation.IN_FRONT, Relation.BEHIND]
            if otype.support and reference not in loaded:
                relations.append(Relation.ON_TOP)
            if (otype.container and reference not in loaded
                    and min(otype.interior_size[:2]) >= max(CATALOG[subject].size[:2]) + 0.01):
                relations.append(Relation.INSIDE)
            rng.shuffle(relations)
            for relation in relations:
                text = f"put the {subject} {relation.phrase} the {reference}"
                instruction = Instruction(subject, reference, relation, text)
                if has_room is None or has_room(instruction):
                    return instruction
    return None


def room_in_truth(workspace: Workspace, truth: Observation, reach: ReachMap) -> Callable[[Instruction], bool]:
    """Does the table, as the simulator knows it, leave a place for an instruction? Some pixel of the truth's frame
    where the relation oracle says it would clearly hold for a small object set down there (the oracle maps, at
    least `CLEAR_ROOM`) is free for the subject (the sampler's mask on the exact scene: surface, clearance from
    every other object, reach).

    The benchmark's, not the assistant's: an instruction a person would not give (the left of the teddy bear
    taken up by a tray) is not drawn, as the study draws scenes with room for their relation; the assistant
    decides from its camera as always.
    """
    world = workspace.world
    scene = scene_model(world, truth, "oracle", own_segments=(workspace.robot.body,))
    oracle = OracleHeatmaps(world)
    maps: dict[str, Heatmaps] = {}  # per reference: the oracle's map of each relation

    def has_room(instruction: Instruction) -> bool:
        if instruction.reference not in maps:  # the oracle reads the reference from the world: no box
            maps[instruction.reference] = oracle.predict(truth, instruction.reference, None)  # type: ignore[arg-type]
        holds = maps[instruction.reference].of(instruction.relation) >= CLEAR_ROOM
        try:
            mask, _ = placement_mask(scene, instruction.reference, instruction.relation,
                                     held_radius(world.objects[instruction.subject].extents), reachable=reach,
                                     held=instruction.subject)
        except AssistantError:  # the reference is not in the frame at all
            return False
        return bool((holds & mask.allowed).any())

    return has_room


def _middle(obj) -> tuple[float, float]:
    top = obj.top if len(obj.top) >= 3 else obj.seen_footprint
    x, y = (top.min(axis=0) + top.max(axis=0)) / 2
    return float(x), float(y)


def holding(scene: PerceivedScene) -> set[str]:
    """Objects seen carrying another: its middle inside their opening (a container) or on their top (a support,
    its foot at that top). They are not picked, nor offered for "on top" or "inside" again."""
    import cv2

    loaded = set()
    for name, obj in scene.objects.items():
        if not len(obj.top) and not len(obj.seen_footprint):
            continue
        middle = _middle(obj)
        foot = float(np.percentile(obj.points[:, 2], 1.0)) if len(obj.points) else float(obj.top_z - obj.height)
        for other, carrier in scene.objects.items():
            if other == name:
                continue
            interior = carrier.interior
            if interior is not None and len(interior.opening) >= 3:
                outline, fits = interior.opening, True
            elif len(carrier.top) >= 3:
                outline, fits = carrier.top, abs(foot - carrier.top_z) < 0.02
            else:
                continue
            if fits and cv2.pointPolygonTest(outline.astype(np.float32).reshape(-1, 1, 2), middle, False) >= 0:
                loaded.add(other)
    return loaded


def below_a_rim(scene: PerceivedScene) -> set[str]:
    """Objects seen lying in a container (the middle of their top inside its opening) with their top below its rim:
    a top-down hand, wider than the opening, cannot come down to them."""
    import cv2

    buried = set()
    for name, obj in scene.objects.items():
        top = obj.top if len(obj.top) >= 3 else obj.seen_footprint
        if not len(top):
            continue
        x, y = (top.min(axis=0) + top.max(axis=0)) / 2
        for other, container in scene.objects.items():
            interior = container.interior
            if other == name or interior is None or len(interior.opening) < 3:
                continue
            opening = interior.opening.astype(np.float32).reshape(-1, 1, 2)
            if cv2.pointPolygonTest(opening, (float(x), float(y)), False) >= 0 and obj.top_z < interior.rim_z:
                buried.add(name)
    return buried


@dataclass
class ChainResult:
    seed: int
    steps: list[dict] = field(default_factory=list)
    skipped: bool = False
    """No first instruction could be drawn in this scene: it is no chain task (see the module docstring)."""

    @property
    def length(self) -> int:
        """Instructions done in a row from the start."""
        done = 0
        for step in self.steps:
            if not step.get("success"):
                break
            done += 1
        return done


@dataclass(frozen=True)
class ChainsReport:
    robot: str
    condition: str
    heatmaps: str
    length: int
    chains: list[ChainResult]
    seconds: float
    skipped: tuple[int, ...] = ()
    """Scene seeds skipped: no first instruction could be drawn in them."""

    @property
    def success_after(self) -> list[float]:
        return [float(np.mean([c.length >= k for c in self.chains])) for k in range(1, self.length + 1)]

    @property
    def average_length(self) -> float:
        return float(np.mean([c.length for c in self.chains]))

    def pick_counts(self) -> tuple[int, int, Counter]:
        tried = succeeded = 0
        failures: Counter = Counter()
        for chain in self.chains:
            for step in chain.steps:
                stages = (step.get("trial") or {}).get("stages", [])
                names = [s["stage"] for s in stages]
                if "pregrasp" not in names and not any(s["stage"] == "grasp_ik" and s["status"] != "ok"
                                                       for s in stages):
                    continue
                tried += 1
                failed = next((s for s in stages if s["stage"] in PICK_STAGES and s["status"] != "ok"), None)
                if failed is None:
                    succeeded += 1
                else:
                    failures[f"{failed['stage']}: {failed['status']}"] += 1
        return tried, succeeded, failures

    def to_json(self) -> dict:
        tried, succeeded, failures = self.pick_counts()
        statuses = Counter(s.get("status") for c in self.chains for s in c.steps if not s.get("success"))
        return {
            "robot": self.robot, "condition": self.condition, "heatmaps": self.heatmaps, "chains": len(self.chains),
            "length": self.length, "success_after": [round(v, 4) for v in self.success_after],
            "average_length": round(self.average_length, 4),
            "picks": tried, "pick_success": round(succeeded / tried, 4) if tried else None,
            "pick_failures": dict(failures), "step_failures": dict(statuses),
            "confirmations": sum(1 for c in self.chains for s in c.steps if s.get("asked_back") is not None),
            "confirmations_declined": sum(1 for c in self.chains for s in c.steps
                                          if s.get("asked_back") is not None and s.get("answer") == "no"),
            "seconds": round(self.seconds, 1), "skipped_scenes": list(self.skipped),
            "per_chain": [{"seed": c.seed, "length": c.length,
                           "steps": [{"utterance": s.get("utterance"), "heard": s.get("heard"),
                                      "asked_back": s.get("asked_back") is not None, "answer": s.get("answer"),
                                      "status": s.get("status"), "success": bool(s.get("success")),
                                      "likert": (s.get("trial") or {}).get("likert")} for s in c.steps]}
                          for c in self.chains],
        }


def evaluate_chains(chains: int, length: int, robot: str = "panda", condition: str = "text", first_seed: int = 0,
                    heatmaps: str = "auto", progress: bool = False, scene_for=None,
                    executor: Executor | None = None) -> ChainsReport:
    """Run `chains` chains of `length` instructions (see the module docstring), each chain one item of `executor`
    (default: here, one after another); the report lists them by seed whichever order they finished in."""
    executor = executor or LocalExecutor()
    profile = get_profile(robot)
    setup = _ChainSetup(condition)
    if condition == "speech":
        setup.keep(setup.build())  # the recognizer loads here first: a missing one fails before any chain runs
    here = executor.name == "local"
    results: list[ChainResult] = []
    skipped: list[int] = []
    started = time.perf_counter()
    next_seed = first_seed
    while len(results) < chains:  # rounds: a skipped scene is replaced by the next seed
        wanted = chains - len(results)
        jobs = [_ChainJob(len(results) + k, chains, next_seed + k, length, robot, condition, heatmaps, scene_for,
                          progress and here) for k in range(wanted)]
        next_seed += wanted
        found: list[ChainResult | None] = [None] * wanted
        for position, result in executor.map(_chain_item, jobs, setup=setup):
            found[position] = result
            if progress and not here:  # a worker's lines do not reach this terminal: say what the chain did
                for k, step in enumerate(result.steps, 1):
                    print(f"chain {jobs[position].index + 1}/{chains} (seed {result.seed}) step {k}: "
                          f"{step.get('utterance')}: {step.get('status')}", file=sys.stderr, flush=True)
        for result in found:
            if result is None:
                continue
            if result.skipped:
                skipped.append(result.seed)
            else:
                results.append(result)
        if len(skipped) > 10 * chains + 10:
            break  # a generator that yields no chain task: report what there is
    return ChainsReport(profile.name, condition, heatmaps, length, results[:chains], time.perf_counter() - started,
                        tuple(skipped))


@dataclass(frozen=True)
class _ChainJob:
    index: int
    chains: int
    seed: int
    length: int
    robot: str
    condition: str
    heatmaps: str
    scene_for: object
    echo: bool


class _ChainSetup:
    """The parser and (speech) recognizer every chain shares, built once per process: the driver's is kept, a copy
    sent to a worker (Ray) builds its own there."""

    def __init__(self, condition: str) -> None:
        self.condition = condition
        self._built: tuple[Parser, object] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_built": None}

    def build(self) -> tuple[Parser, object]:
        parser = Parser(load_vocabulary())
        recognizer = None
        if self.condition == "speech":
            from assistant.speech.engines import make_recognizer

            recognizer = make_recognizer("pocketsphinx", parser.vocabulary)
        return parser, recognizer

    def keep(self, built: tuple[Parser, object]) -> None:
        self._built = built

    def __call__(self) -> tuple[Parser, object]:
        if self._built is None:
            self._built = self.build()
        return self._built


def _chain_item(state: tuple[Parser, object], job: _ChainJob) -> ChainResult:
    """One item: chain `job.index` in its own scene and session, until its first failure."""
    from assistant.scene.generator import scene_from_seed

    parser, recognizer = state
    seed, condition = job.seed, job.condition
    profile = get_profile(job.robot)
    spec: SceneSpec = (job.scene_for or scene_from_seed)(seed)
    result = ChainResult(seed)
    with tempfile.TemporaryDirectory(prefix="assistant-chains-") as scratch, \
            Workspace(spec, f"seed {seed}", job.robot) as workspace:
        provider, _ = make_provider(job.heatmaps, workspace.world)  # the oracle reads this world; weights are cached
        session = Session(workspace, SessionSettings(robot=job.robot, heatmaps=job.heatmaps, seed=seed * 100),
                          provider, parser, recognizer)
        rng = np.random.default_rng([seed, 5])
        reach = load_reach_map(workspace.robot.kinematics)
        loaded: set[str] = set()
        resting_on: dict[str, str] = {}
        for _ in range(job.length):
            seen = session.view.scene.objects if session.view is not None else {}
            on_table = [name for name in workspace.on_table() if name in seen]  # what the camera sees there
            scene = session.view.scene if session.view is not None else None
            seen_loaded = (holding(scene) | below_a_rim(scene)) if scene is not None else set()
            has_room = room_in_truth(workspace, session.view.truth, reach) if session.view is not None else None
            instruction = next_instruction(rng, on_table, loaded | seen_loaded, resting_on, profile.gripper_max_width,
                                           has_room)
            if instruction is None:
                if not result.steps:
                    result.skipped = True
                    break
                result.steps.append({"utterance": None, "status": "no_instruction", "success": False})
                break
            if condition == "speech":
                from assistant.session.speaker import synthesize

                audio = synthesize(instruction.text, Path(scratch) / f"{seed}_{len(result.steps)}.wav")
                utterance = Utterance(None, audio, "espeak-ng", time.perf_counter())
            else:
                utterance = Utterance(instruction.text, None, "typed", time.perf_counter())
            record = session.handle(utterance)
            heard_text = record.get("utterance")
            asked = record.get("instruction") if record.get("status") == "asked_back" else None
            if asked is not None:  # the user answers truthfully, in the same voice
                from assistant.session.speaker import synthesize

                right = (asked.get("subject"), asked.get("reference"), asked.get("relation")) == (
                    instruction.subject, instruction.reference, instruction.relation.value)
                answer = "yes" if right else "no"
                audio = synthesize(answer, Path(scratch) / f"{seed}_{len(result.steps)}_answer.wav")
                record = session.handle(Utterance(None, audio, "espeak-ng", time.perf_counter()))
                record.update(asked_back=asked, answer=answer, answer_heard=record.get("utterance"))
                if not right:
                    record.update(success=False, status="misheard")  # asked back a wrong instruction: no move
            record["heard"] = heard_text
            record["utterance"] = instruction.text
            understood = record.get("instruction") or {}
            if record.get("success") and (understood.get("subject"), understood.get("reference"),
                                          understood.get("relation")) != (
                    instruction.subject, instruction.reference, instruction.relation.value):
                record.update(success=False, status="misheard")  # it did something, but not what was asked
            result.steps.append(record)
            if job.echo:
                print(f"chain {job.index + 1}/{job.chains} (seed {seed}) step {len(result.steps)}: "
                      f"{instruction.text}: {record.get('status')}", file=sys.stderr, flush=True)
            if not record.get("success"):
                break
            resting_on.pop(instruction.subject, None)
            if instruction.relation in (Relation.ON_TOP, Relation.INSIDE):
                loaded.add(instruction.reference)
                resting_on[instruction.subject] = instruction.reference
    return result
