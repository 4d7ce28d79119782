"""A session: one world and one loaded model, taking one utterance after another.

    with Workspace(spec, "default", "panda") as workspace:
        session = Session(workspace, SessionSettings(), provider, Parser(load_vocabulary()))
        record = session.handle(Utterance("put the can on top of the plate", None, "typed", time.perf_counter()))

Each utterance is one step, and every step is answered (`record["reply"]`):

- an instruction is carried out by the pipeline's per-instruction code (`carry_out`, shared with
  `assistant run`): a subject standing in the scene is picked first, one in the gripper placed;
- "undo" puts the object the last instruction moved back where the assistant saw it before (it
  picks it from where it is now; an object that had been handed over goes back into the hand);
- "again" carries out the last instruction once more, with a new draw of the place;
- "stop" / "cancel": nothing moves (a question waiting for yes or no is dropped); said while the arm
  moves (barge-in, `assistant.session.barge_in`: `halt` is set), the arm halts where it is and holds: the
  step's status is "halted", an object in the hand stays there ("Stopped. I am holding the can."), and
  the next instruction starts from wherever the arm is;
- with `confirm`, an instruction is first said back ("I will put ...; shall I?") and done on
  "yes" only; "no" drops it;
- a spoken instruction heard with a confidence in the recognizer's confirm band (below the acting
  threshold, above the refusing one: `Heard.unsure`) is asked back ("Did you say: put the can on top
  of the plate? Please say yes or no."); "yes" carries it out, "stop" drops it as above, anything else
  drops it ("All right, please say it again."). While the question waits the answer is decoded with a
  grammar of the answers only (`SceneContext.answers`), so no instruction word can be heard into it;
  the answer is taken on its transcript, as every control word is (a one-word answer's confidence
  says little: docs/session.md, "Asking back");
- anything else is answered with what was not understood, and nothing moves.

After each step that moved the arm the assistant looks again (one frame, the perceived scene,
fused with the scene its earlier looks showed: an object that stayed put and that the arm did not
touch keeps the footprint both frames allow, `assistant.perception.fusion`): where it now sees
every object is the step's `objects` (the log's account of the table, which undo uses); the
object in the gripper is "gripper". `response_seconds` is the time from the
end of the utterance (the typed line, or the end of speech) to the first arm motion.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from assistant.errors import AssistantError
from assistant.language.context import SceneContext
from assistant.language.errors import NotUnderstoodError
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.motion.execution import HaltCheck
from assistant.motion.grasp import grasp_target
from assistant.motion.pick import PickSettings, pick
from assistant.motion.place import place
from assistant.motion.planning import MotionStatus
from assistant.pipeline.run import RunRequest, View, Workspace, carry_out, clear_start, go_home, look
from assistant.perception.fusion import fuse
from assistant.perception.scene_model import PerceivedScene
from assistant.placement.heatmaps import HeatmapProvider
from assistant.scene.catalog import CATALOG
from assistant.scene.sensing import SensorSettings
from assistant.session.sources import Utterance
from assistant.speech.recognizer import Recognizer
from assistant.speech.understanding import ANSWER_LIMITS, Unsure, understand
from assistant.stages import StageLog

MOTION_STAGES = ("clear", "pregrasp", "approach")
"""The stages whose start is the arm's first motion of a step."""
GRIPPER = "gripper"


@dataclass(frozen=True)
class SessionSettings:
    robot: str = "panda"
    heatmaps: str = "auto"
    spatial_weights: Path | None = None
    seed: int = 0
    """Seed of the first step's draw and sensor noise; step k uses seed + k."""
    sensor: SensorSettings = SensorSettings()
    scene_knowledge: str = "perceived"
    confirm: bool = False
    """Say what it will do and wait for yes or no before the arm moves."""
    out: Path | None = None
    """Per-step images go to out/step_NNN/."""


@dataclass(frozen=True)
class Move:
    """What an instruction moved, for undo: the object and where its bottom stood (None: it was handed over)."""

    name: str
    origin: tuple[float, float, float] | None


@dataclass
class SessionState:
    history: list[Move] = field(default_factory=list)
    last: Instruction | None = None
    pending: Instruction | None = None
    asked_back: bool = False
    """The pending instruction is one the recognizer was unsure of ("Did you say ...?"), not a --confirm question."""
    positions: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Where the assistant last saw each object (bottom centre, world metres)."""


def object_positions(scene: PerceivedScene) -> dict[str, tuple[float, float, float]]:
    """The perceived bottom centre of every object seen: the middle of its top surface, at its lowest seen point
    (the table, or the top of what it stands on: its height above the table plane would reach through a plate)."""
    positions = {}
    for name, obj in scene.objects.items():
        outline = obj.top if len(obj.top) >= 3 else obj.seen_footprint
        x, y = (outline.min(axis=0) + outline.max(axis=0)) / 2
        foot = float(np.percentile(obj.points[:, 2], 1.0)) if len(obj.points) else float(obj.top_z - obj.height)
        positions[name] = (round(float(x), 4), round(float(y), 4), round(foot, 4))
    return positions


class Session:
    """One persistent world and loaded model (see the module docstring)."""

    def __init__(self, workspace: Workspace, settings: SessionSettings, provider: HeatmapProvider, parser: Parser,
                 recognizer: Recognizer | None = None, reply: Callable[[str], None] | None = None,
                 halt: HaltCheck | None = None) -> None:
        self.workspace = workspace
        self.settings = settings
        self.provider = provider
        self.parser = parser
        self.recognizer = recognizer
        self.reply = reply or (lambda text: None)
        self.halt = halt
        """Polled while the arm moves (barge-in); None: nothing is polled (typed sessions)."""
        self.state = SessionState()
        self.step = 0
        self.view: View | None = None
        """The last look, taken when the scene last changed (the next instruction starts from it)."""
        self.known: PerceivedScene | None = None
        """The scene as the looks so far show it: each new frame fused with this one (`perception.fusion`)."""
        self.touched: set[str] = set()
        """What the arm moved since the last look: taken from the next frame alone."""
        self.state.positions = object_positions(self._look(settings.seed).scene)

    # -- looking -------------------------------------------------------------------------------
    def _look(self, seed: int) -> View:
        request = RunRequest(None, self.workspace.spec, self.workspace.label, seed=seed,  # type: ignore[arg-type]
                             sensor=self.settings.sensor, scene_knowledge=self.settings.scene_knowledge)
        view = look(self.workspace, request)
        if self.known is not None:
            view = replace(view, scene=fuse(self.known, view.scene, self.touched))
        self.known, self.touched, self.view = view.scene, set(), view
        return view

    def table(self) -> dict[str, list[float] | str]:
        """The log's account of the table: each object's perceived position, "gripper" for the held one."""
        held = self.workspace.robot.held
        objects: dict[str, list[float] | str] = {name: list(xyz) for name, xyz in sorted(self.state.positions.items())}
        if held is not None:
            objects[held.name] = GRIPPER
        return objects

    def _relook(self) -> None:
        scene = self._look(self.settings.seed + self.step).scene
        held = self.workspace.robot.held
        self.state.positions = {name: xyz for name, xyz in object_positions(scene).items()
                                if held is None or name != held.name}

    # -- one step --------------------------------------------------------------------------------
    def handle(self, utterance: Utterance) -> dict:
        """Answer one utterance; returns the step's record (its `reply` has been said)."""
        self.step += 1
        started = time.perf_counter()
        record: dict = {"step": self.step, "where": utterance.where, "utterance": utterance.text}
        text, heard_error, unsure = utterance.text, None, None
        if utterance.audio is not None:
            text, heard_error, unsure = self._hear(utterance)
            record["utterance"] = text
        control = self.parser.control(text) if text else None
        if self.state.asked_back:
            record.update(self._answer(control, utterance))
        elif control is not None:
            record.update(self._control(control, utterance))
        elif unsure is not None:
            self.state.pending, self.state.asked_back = unsure.instruction, True
            record.update(kind="question", status="asked_back", moved=False, instruction=unsure.instruction.to_json(),
                          confidence=unsure.confidence, reply=unsure.question())
        elif heard_error is not None:
            record.update(kind="not_understood", status="not_understood", moved=False,
                          reply=f"Sorry, I did not understand: {heard_error} Please say it again.")
            self.state.pending = None
        else:
            try:
                instruction = self.parser.parse(text)
            except NotUnderstoodError as error:
                record.update(kind="not_understood", status="not_understood", moved=False,
                              reply=f"Sorry, I did not understand: {error}. Please say it again.")
                self.state.pending = None
            else:
                if self.settings.confirm:
                    self.state.pending = instruction
                    record.update(kind="question", status="waiting", moved=False, instruction=instruction.to_json(),
                                  reply=f"I will {_say(instruction)}. Shall I? Say yes or no.")
                else:
                    record.update(self._instruct(instruction, utterance))
        if record.get("moved"):
            self._relook()
        record["objects"] = self.table()
        record["held"] = self.workspace.robot.held.name if self.workspace.robot.held is not None else None
        record["seconds"] = round(time.perf_counter() - started, 3)
        self.reply(record["reply"])
        return record

    def listening_context(self) -> SceneContext:
        """What the session listens for now: any graspable subject, the objects on the table, the control words."""
        subjects = [n for n, t in CATALOG.items() if t.graspable]
        return SceneContext(frozenset(subjects), frozenset(self.workspace.on_table()), controls=True)

    def _hear(self, utterance: Utterance) -> tuple[str | None, str | None, Unsure | None]:
        """(transcript, why it was not understood, the instruction to ask back); while a question asked back
        waits, only its answers are listened for."""
        if self.recognizer is None:
            return None, "no speech recognizer is loaded", None
        if self.state.asked_back:  # one word: its own grammar and length bounds
            heard = understand(utterance.audio, self.recognizer, self.parser, SceneContext(answers=True), ANSWER_LIMITS)
        else:
            heard = understand(utterance.audio, self.recognizer, self.parser, self.listening_context())
        transcript = heard.recognition.transcript if heard.recognition is not None else None
        if heard.ok or (transcript and self.parser.control(transcript)):
            return transcript, None, None
        if heard.unsure is not None:
            return transcript, None, heard.unsure
        return transcript, str(heard.error), None

    def _answer(self, control: str | None, utterance: Utterance) -> dict:
        """The answer to "Did you say ...?": "yes" carries the instruction out, "stop" drops it, anything else too."""
        pending, self.state.pending, self.state.asked_back = self.state.pending, None, False
        assert pending is not None
        if control == "yes":
            return {**self._instruct(pending, utterance, kind="yes"), "confirmed": True}
        if control == "stop":
            return dict(kind="stop", status="stopped", moved=False,
                        reply=f"Stopped. Nothing is moving. I will not {_say(pending)}.")
        return dict(kind="no" if control == "no" else "not_understood", status="declined", moved=False,
                    reply="All right, please say it again.")

    def _control(self, control: str, utterance: Utterance) -> dict:
        pending, self.state.pending = self.state.pending, None
        if control == "yes":
            if pending is None:
                return dict(kind="yes", status="nothing_asked", moved=False, reply="There is nothing to say yes to.")
            return self._instruct(pending, utterance, kind="yes")
        if control == "no":
            if pending is None:
                return dict(kind="no", status="nothing_asked", moved=False, reply="There is nothing to say no to.")
            return dict(kind="no", status="declined", moved=False, reply=f"All right, I will not {_say(pending)}.")
        if control == "stop":
            dropped = f" I will not {_say(pending)}." if pending else ""
            return dict(kind="stop", status="stopped", moved=False, reply=f"Stopped. Nothing is moving.{dropped}")
        if control == "again":
            if self.state.last is None:
                return dict(kind="again", status="nothing_to_repeat", moved=False,
                            reply="There is no instruction to do again yet.")
            return self._instruct(self.state.last, utterance, kind="again")
        return self._undo(utterance)

    def _instruct(self, instruction: Instruction, utterance: Utterance, kind: str = "instruction") -> dict:
        settings, workspace = self.settings, self.workspace
        self.state.last = instruction
        origin = self.state.positions.get(instruction.subject)
        held_before = workspace.robot.held.name if workspace.robot.held is not None else None
        out = settings.out / f"step_{self.step:03d}" if settings.out is not None else None
        request = RunRequest(instruction, workspace.spec, workspace.label, robot=settings.robot,
                             heatmaps=settings.heatmaps, spatial_weights=settings.spatial_weights,
                             seed=settings.seed + self.step, out=out, transcript=utterance.text,
                             sensor=settings.sensor, scene_knowledge=settings.scene_knowledge,
                             keep_neighbours_graspable=True)
        view = self.view or self._look(settings.seed + self.step)  # before `started`: a look it waits for counts
        started = time.perf_counter()
        self.view = None  # used once: the step changes the scene
        self.touched.add(instruction.subject)
        try:
            trial = carry_out(workspace, request, self.provider, view, self.halt)
        except AssistantError as error:
            moved = workspace.robot.held is not None and workspace.robot.held.name != held_before
            if moved:  # picked, then no place for it: it stays in the hand until told where
                self.state.history.append(Move(instruction.subject, origin))
            return dict(kind=kind, status=_status_of(error), moved=moved, instruction=instruction.to_json(),
                        reply=f"I cannot {_say(instruction)}: {error}.")
        record = trial.to_json()
        stages = record["stages"]
        first = next((i for i, s in enumerate(stages) if s["stage"] in MOTION_STAGES), None)
        response = None
        if first is not None:
            response = round(started - utterance.ended_at + sum(s["seconds"] for s in stages[:first]), 3)
        moved = first is not None
        halted = trial.status == MotionStatus.HALTED.value
        shifted = not halted or _shifted(workspace, instruction.subject, stages)  # halted before it was taken: not
        if moved and shifted and held_before != instruction.subject:
            self.state.history.append(Move(instruction.subject, origin if held_before is None else None))
        if halted:
            reply = _stopped(workspace, instruction.subject, stages)
        elif trial.success:
            reply = f"Done: the {instruction.subject} is {instruction.relation.phrase} the {instruction.reference}."
        else:
            reply = f"I tried to {_say(instruction)}, but it did not work out ({trial.status.replace('_', ' ')})."
            if workspace.robot.held is not None:
                reply += f" I am holding the {workspace.robot.held.name}."
        return dict(kind=kind, status=trial.status, success=trial.success, moved=moved, response_seconds=response,
                    instruction=instruction.to_json(), reply=reply, trial=record)

    def _undo(self, utterance: Utterance) -> dict:
        workspace, robot = self.workspace, self.workspace.robot
        if not self.state.history:
            return dict(kind="undo", status="nothing_to_undo", moved=False, reply="There is nothing to undo.")
        move = self.state.history[-1]
        if robot.held is not None and robot.held.name != move.name:
            return dict(kind="undo", status="holding_another", moved=False,
                        reply=f"I am holding the {robot.held.name}; tell me where to put it first.")
        log = StageLog()
        started = time.perf_counter()
        scene = (self.view or self._look(self.settings.seed + self.step)).scene
        self.view = None
        self.touched.add(move.name)
        planning = workspace.planning(scene) if self.settings.scene_knowledge == "perceived" else None
        try:
            if not clear_start(robot, planning, log, self.halt):
                return self._undo_record(log, started, utterance, False, MotionStatus.HALTED.value,
                                         _stopped(workspace, move.name, [s.to_json() for s in log.outcomes]))
            if robot.held is None:
                otype = workspace.world.objects[move.name].otype
                target = grasp_target(scene.require(move.name), otype.shape, workspace.profile, scene.plane,
                                      graspable=otype.graspable,
                                      neighbours=scene.obstacles(exclude=(move.name,)))
                picked = pick(robot, target, PickSettings(), planning, self.halt)
                log.extend(picked.stages)
                if picked.halted:
                    return self._undo_record(log, started, utterance, False, picked.status,
                                             _stopped(workspace, move.name, [s.to_json() for s in log.outcomes]))
                if not picked.success:
                    if picked.moved:
                        go_home(robot, planning, log, halt=self.halt)
                    return self._undo_record(log, started, utterance, False, picked.status,
                                             f"I could not pick up the {move.name} ({picked.status.replace('_', ' ')}).")
                if planning is not None:
                    planning = workspace.planning(scene)
            if move.origin is None:
                go_home(robot, planning, log, halt=self.halt)
                self.state.history.pop()
                return self._undo_record(log, started, utterance, True, "ok",
                                         f"I have the {move.name} in my hand again, as before.")
            outcome = place(workspace.world, robot, move.name, move.origin, planning=planning, halt=self.halt)
            log.extend(outcome.stages)
        except AssistantError as error:
            return dict(kind="undo", status=_status_of(error), moved=False, reply=f"I cannot undo that: {error}.")
        if outcome.success:
            self.state.history.pop()
            return self._undo_record(log, started, utterance, True, "ok", f"I put the {move.name} back.")
        if outcome.status is MotionStatus.HALTED:
            return self._undo_record(log, started, utterance, False, outcome.status.value,
                                     _stopped(workspace, move.name, [s.to_json() for s in log.outcomes]))
        held = f" I am holding the {move.name}." if robot.held is not None else ""
        return self._undo_record(log, started, utterance, False, outcome.status.value,
                                 f"I could not put the {move.name} back ({outcome.status.value.replace('_', ' ')}).{held}")

    def _undo_record(self, log: StageLog, started: float, utterance: Utterance, success: bool, status: str,
                     reply: str) -> dict:
        stages = [s.to_json() for s in log.outcomes]
        first = next((i for i, s in enumerate(stages) if s["stage"] in MOTION_STAGES), None)
        response = None if first is None else round(started - utterance.ended_at
                                                    + sum(s["seconds"] for s in stages[:first]), 3)
        return dict(kind="undo", status=status, success=success, moved=bool(stages), response_seconds=response,
                    reply=reply, stages=stages)


def _say(instruction: Instruction) -> str:
    return f"put the {instruction.subject} {instruction.relation.phrase} the {instruction.reference}"


def _shifted(workspace: Workspace, subject: str, stages: list[dict]) -> bool:
    """Did a halted step move its subject: in the hand now, or let go of (placed) before the halt?"""
    held = workspace.robot.held
    return (held is not None and held.name == subject) or any(s["stage"] == "release" for s in stages)


def _stopped(workspace: Workspace, subject: str, stages: list[dict]) -> str:
    """The reply to a halt: what the hand holds (where the arm stopped is the halted stage's message)."""
    held = workspace.robot.held
    if held is not None:
        return f"Stopped. I am holding the {held.name}."
    if any(s["stage"] == "release" for s in stages):
        return f"Stopped. I had already let go of the {subject}."
    return "Stopped. I am not holding anything."


def _status_of(error: AssistantError) -> str:
    name = type(error).__name__.removesuffix("Error")
    return "".join(f"_{c.lower()}" if c.isupper() else c for c in name)[1:]

