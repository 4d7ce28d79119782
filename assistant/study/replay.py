"""`assistant study replay`: every trial of a study file through the real pipeline, resumable.

    replay_study(load_study(Path("studies/paper.json")), Path("runs/paper"), ReplaySettings(speech="audio"))

Output folder:

* `replay.json`: what is being replayed (study fingerprint, speech mode, robot, heatmaps, and
  the sensor model unless it is perfect); a rerun with other settings on the same folder is
  refused instead of mixing two replays;
* `study.json`: a copy of the study file;
* `trials.jsonl`: the trial log (`assistant.study.log`), one record per finished trial;
* `audio/`: with `--speech audio`, the synthesized WAVs (`P01_03_try0.wav`, ...).

Resume: trials are replayed in study order; on start the log is read (a torn last line from an
interrupted write is cut away), and every trial whose (participant, index) is logged is skipped.
A record is appended and fsynced only when its trial is complete, so a kill loses at most the
trial in flight, which the rerun does again from scratch.

Speech (`--speech audio`): the participant's phrasing is synthesized in their voice (`--voice
festival-slt`: in a synthesizer family the speech settings were never tuned on, with the
participant's speed and pitch as a variant), recognized
by PocketSphinx and parsed (`assistant.speech.understanding.understand`), listening for the
objects of the trial's scene only (`assistant.pipeline.run.listening_context`: the held subject
and the objects on the table), as `assistant run --wav/--mic` does; where the subjects start on
the table, the subject is one of the graspable objects there (`listening_for`). When the assistant does
not understand (silence, rejection, not an instruction), the participant repeats, as in the
paper: up to `repeats` more times, each at a slightly different speed (-15, +15 words per
minute). A well-formed but different instruction (misheard object or relation) is what a real
robot would carry out; it is logged as a speech failure without running the arm. An instruction
heard with a confidence in the confirm band is asked back ("Did you say ...?", as `assistant
session` asks): the participant answers truthfully in the same voice, "yes" when it is the
instruction they gave, else "no" and they repeat; the answer is decoded with the answers-only
grammar, and the try records that it was asked back and confirmed.

Subject on the table (a study file whose `subject_start` is "table", `study make --pick`): the
scene holds nothing, so each trial picks the subject from the table before it places it
(`assistant.pipeline.run.carry_out`); a failed pick is the record's `failure_stage`, named by its
stage (grasp_ik, grasp_check, ...; `assistant.study.records`), and each record says where its
subject started.

Parallel: each trial is one item of an `assistant.executors.Executor` (`--executor ray`: a Ray
task; every trial draws from its own seed, so where it runs does not change its record). The
driver alone writes the log, in study order: a trial that finishes early is held until those
before it are logged, so a killed driver loses at most the trials in flight, as above. A local
pool is not offered: a trial takes seconds, and PyBullet worlds are per-process.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from assistant import __version__
from assistant.errors import SimulationError, UsageError
from assistant.executors import Executor, LocalExecutor
from assistant.language.context import SceneContext
from assistant.language.errors import NotUnderstoodError
from assistant.language.grammar import Vocabulary
from assistant.language.instruction import Instruction
from assistant.language.parser import Parser
from assistant.locks import folder_lock
from assistant.motion.grasp import TooBigToGraspError
from assistant.pipeline.run import (
    RunRequest,
    SceneMismatchError,
    listening_context,
    run_instruction,
)
from assistant.perception.scene_model import CannotSeeError
from assistant.placement.sampler import NoPlacementError
from assistant.scene.catalog import CATALOG
from assistant.scene.scene_file import SceneSpec
from assistant.scene.sensing import SensorSettings
from assistant.speech.audio import read_wav
from assistant.speech.errors import NoSpeechError, RejectedSpeechError
from assistant.speech.recognizer import Recognizer
from assistant.speech.understanding import ANSWER_LIMITS, understand
from assistant.speech.synthesis import DEFAULT_VOICE, check_tools, synthesize
from assistant.study.log import TrialLog
from assistant.study.records import SpeechTry, TrialRecord, failure_stage_of
from assistant.study.study_file import Participant, Study, StudyTrial

REPLAY_FORMAT = "assistant-replay/1"
SPEECH_MODES = ("text", "audio")
REPEAT_SPEED_STEPS = (0, -15, 15)


@dataclass(frozen=True)
class ReplaySettings:
    speech: str = "text"
    robot: str = "panda"
    heatmaps: str = "auto"
    repeats: int = 2
    """How often a participant repeats an instruction the assistant did not understand."""
    acoustic_model: str | None = None
    """An adapted PocketSphinx model (`assistant train asr`) for --speech audio; None: the wheel's."""
    sensor: SensorSettings | None = None
    """The sensor model every trial is perceived through; None: the study file's `sensor`."""
    scene_knowledge: str | None = None
    """What the decisions know of the scene (`--scene-knowledge`); None: the study file's `scene_knowledge`."""
    engine: str = "pocketsphinx"
    """--speech audio: the recognizer that hears the phrasings (`assistant.speech.engines`, resolved: not "auto")."""
    voice: str = "espeak"
    """--speech audio: the synthesizer family that says the phrasings (`assistant.speech.synthesis.FAMILIES`);
    a festival family says them with each participant's speed and pitch as a variant of its one voice."""

    def to_json(self) -> dict:
        settings = {"speech": self.speech, "robot": self.robot, "heatmaps": self.heatmaps, "repeats": self.repeats}
        if self.acoustic_model is not None:  # absent otherwise, so earlier replays still resume
            settings["acoustic_model"] = self.acoustic_model
        if self.sensor is not None and not self.sensor.is_perfect:  # likewise
            settings["sensor"] = self.sensor.to_json()
        if self.scene_knowledge not in (None, "perceived"):  # likewise
            settings["scene_knowledge"] = self.scene_knowledge
        if self.voice != "espeak":  # likewise
            settings["voice"] = self.voice
        if self.speech == "audio" and self.engine != "pocketsphinx":  # likewise
            settings["engine"] = self.engine
        return settings


@dataclass(frozen=True)
class ReplayResult:
    done_before: int
    ran: int
    total: int
    log: Path
    repaired: bool
    """A torn last line of an interrupted run was cut away."""


def replay_study(study: Study, out: Path, settings: ReplaySettings, vocabulary: Vocabulary,
                 recognizer_factory: Callable[[], Recognizer] | None = None, progress: bool = True,
                 executor: Executor | None = None) -> ReplayResult:
    """Replay every trial not logged yet, each an item of `executor` (default: here, one after another)."""
    if settings.speech not in SPEECH_MODES:
        raise UsageError(f"--speech {settings.speech!r}: choose one of {', '.join(SPEECH_MODES)}")
    if not 0 <= settings.repeats <= len(REPEAT_SPEED_STEPS) - 1:
        raise UsageError(f"repeats must be 0..{len(REPEAT_SPEED_STEPS) - 1}")
    if settings.sensor is None:
        settings = replace(settings, sensor=study.sensor)
    if settings.scene_knowledge is None:
        settings = replace(settings, scene_knowledge=study.scene_knowledge)
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out, "study replay"):  # a second replay into `out` is refused: it would log every trial twice
        return _replay_locked(study, out, settings, vocabulary, recognizer_factory, progress,
                              executor or LocalExecutor())


def _replay_locked(study: Study, out: Path, settings: ReplaySettings, vocabulary: Vocabulary,
                   recognizer_factory: Callable[[], Recognizer] | None, progress: bool,
                   executor: Executor) -> ReplayResult:
    setup = _TrialSetup(vocabulary, recognizer_factory if settings.speech == "audio" else None)
    if settings.speech == "audio":
        check_tools(settings.voice)
        if recognizer_factory is None:
            raise UsageError("--speech audio needs a recognizer")
    setup.keep(setup.build())  # the recognizer loads here first: a failed start claims nothing
    _check_or_write_manifest(out, study, settings)  # once the replay can run
    all_trials = study.trials()
    with TrialLog.open(out / "trials.jsonl") as log:
        done = {r.key for r in log.records}
        todo = [(p, t) for p, t in all_trials if (p.id, t.index) not in done]
        bar = tqdm(total=len(all_trials), initial=len(all_trials) - len(todo), desc="study replay", unit="trial",
                   disable=not progress)
        if executor.name != "local":
            bar.set_postfix_str(executor.describe())
        successes = sum(r.success for r in log.records)
        held: dict[int, TrialRecord] = {}
        following = 0
        jobs = [(p, t, settings, out.resolve(), study.subject_start) for p, t in todo]
        try:
            for position, record in executor.map(_trial_item, jobs, setup=setup):
                held[position] = record
                while following in held:  # the log keeps study order, whatever order the trials finish in
                    log.append(held.pop(following))
                    following += 1
                successes += record.success
                bar.update(1)
                bar.set_postfix(success=f"{successes}/{bar.n}")
        finally:
            bar.close()
        return ReplayResult(len(all_trials) - len(todo), len(todo), len(all_trials), log.path, log.repaired)


class _TrialSetup:
    """The parser and recognizer every trial of a replay shares, built once per process: the driver's is kept, a
    copy sent to a worker (Ray) builds its own there."""

    def __init__(self, vocabulary: Vocabulary, recognizer_factory: Callable[[], Recognizer] | None) -> None:
        self.vocabulary, self.recognizer_factory = vocabulary, recognizer_factory
        self._built: tuple[Parser, Recognizer | None] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_built": None}

    def build(self) -> tuple[Parser, Recognizer | None]:
        return Parser(self.vocabulary), self.recognizer_factory() if self.recognizer_factory is not None else None

    def keep(self, built: tuple[Parser, Recognizer | None]) -> None:
        self._built = built

    def __call__(self) -> tuple[Parser, Recognizer | None]:
        if self._built is None:
            self._built = self.build()
        return self._built


def _trial_item(state: tuple[Parser, Recognizer | None], job) -> TrialRecord:
    """One item: one trial, its record returned to the driver, which alone appends to the log."""
    parser, recognizer = state
    participant, trial, settings, out, subject_start = job
    return run_trial(participant, trial, settings, parser, recognizer, out, subject_start)


def _check_or_write_manifest(out: Path, study: Study, settings: ReplaySettings) -> None:
    """Write what this replay is, or check it against the folder's: a folder whose log holds trials of
    other settings is refused; one without a finished trial (a replay that stopped before any) is taken over."""
    manifest = {"format": REPLAY_FORMAT, "study": study.digest(), **settings.to_json()}
    path = out / "replay.json"
    log = out / "trials.jsonl"
    if path.exists() and log.exists() and log.stat().st_size > 0:  # trials were logged under these settings
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            raise UsageError(f"{path} is damaged, and {log} holds trials; use another --out folder") from None
        if old != manifest:
            differs = ", ".join(k for k in manifest if old.get(k) != manifest[k])
            raise UsageError(f"{out} holds a replay with other settings ({differs}); "
                             "use another --out folder or the same study and options")
        return
    (out / "study.json").write_text(study.to_text())
    path.write_text(json.dumps(manifest, indent=1) + "\n")


def run_trial(participant: Participant, trial: StudyTrial, settings: ReplaySettings, parser: Parser,
              recognizer: Recognizer | None, out: Path, subject_start: str = "gripper") -> TrialRecord:
    """One trial, start to finish; every expected failure becomes a record, never an exception.

    `subject_start`: the study's; "table" trials pick their subject first (their scene holds nothing).
    """
    started = time.perf_counter()
    base = dict(participant=participant.id, trial=trial.index, text=trial.text, relation=trial.relation.value,
                subject=trial.subject, reference=trial.reference, scene=trial.scene.to_json(),
                speech_mode=settings.speech, robot=settings.robot, assistant_version=__version__, seed=trial.seed,
                subject_start=subject_start)

    def failed(stage: str, message: str, **more) -> TrialRecord:
        return TrialRecord(**base, heatmaps=settings.heatmaps, heatmap_model=None, success=False, likert=None,
                           rater="none", failure_stage=stage, seconds=time.perf_counter() - started,
                           message=message, **more)

    tries: tuple[SpeechTry, ...] = ()
    transcript = None
    if settings.speech == "text":
        try:
            instruction = parser.parse(trial.text)
        except NotUnderstoodError as error:
            return failed("parsing", str(error))
    else:
        assert recognizer is not None
        instruction, tries, error = _hear(participant, trial, settings.repeats, parser, recognizer, out,
                                          settings.voice, subject_start)
        transcript = tries[-1].transcript
        if instruction is None:
            stage = "speech" if isinstance(error, (NoSpeechError, RejectedSpeechError)) else "parsing"
            return failed(stage, f"not understood after {len(tries)} tries: {error}", transcript=transcript,
                          speech_tries=tries)
    parsed = {"subject": instruction.subject, "reference": instruction.reference, "relation": instruction.relation.value}
    if (instruction.subject, instruction.reference, instruction.relation) != (trial.subject, trial.reference, trial.relation):
        return failed("speech", f"misheard: understood {parsed}", transcript=transcript, parsed=parsed,
                      speech_tries=tries)
    try:
        result = run_instruction(RunRequest(instruction, trial.scene, f"{participant.id} trial {trial.index}",
                                            robot=settings.robot, heatmaps=settings.heatmaps, seed=trial.seed,
                                            transcript=transcript, sensor=settings.sensor or SensorSettings(),
                                            scene_knowledge=settings.scene_knowledge or "perceived"))
    except SceneMismatchError as error:
        return failed("scene", str(error), transcript=transcript, parsed=parsed, speech_tries=tries)
    except CannotSeeError as error:
        return failed("perception", str(error), transcript=transcript, parsed=parsed, speech_tries=tries)
    except TooBigToGraspError as error:  # the perceived subject is wider than the open gripper: no grasp to try
        return failed("grasp_ik", str(error), transcript=transcript, parsed=parsed, speech_tries=tries)
    except NoPlacementError as error:
        return failed("no_reachable_place", str(error), transcript=transcript, parsed=parsed, speech_tries=tries)
    except SimulationError as error:
        return failed("execution", str(error), transcript=transcript, parsed=parsed, speech_tries=tries)
    stages = tuple(s.to_json() for s in result.stages)
    rating = result.rating
    return TrialRecord(
        **base, heatmaps=result.heatmaps, heatmap_model=None if result.heatmaps in ("oracle", "uniform") else result.heatmaps,
        success=result.success, likert=rating.likert if rating else None, rater=rating.rater if rating else "none",
        failure_stage=None if result.success else failure_stage_of(stages), seconds=time.perf_counter() - started,
        transcript=transcript, parsed=parsed, speech_tries=tries, pixel=result.pixel, target=result.target,
        stages=stages, message="; ".join(result.notes),
        extra={"attempts": result.attempts, "score": rating.score if rating else None, "sensor": result.sensor,
               "scene_knowledge": result.scene_knowledge,
               "final_position": list(result.final_position) if result.final_position else None},
    )


def listening_for(scene: SceneSpec, subject_start: str = "gripper") -> SceneContext:
    """What a trial's instruction may name: `listening_context` of its scene; in a study whose subjects start on the
    table, the subject among the graspable objects there (as a handed-over study's is the held one), not any
    graspable object the robot could be handed."""
    context = listening_context(scene)
    if subject_start == "table":
        context = replace(context, subjects=frozenset(o.name for o in scene.objects if CATALOG[o.name].graspable))
    return context


def _hear(participant: Participant, trial: StudyTrial, repeats: int, parser: Parser, recognizer: Recognizer,
          out: Path, family: str = "espeak",
          subject_start: str = "gripper") -> tuple[Instruction | None, tuple[SpeechTry, ...], NotUnderstoodError | None]:
    voice = participant.voice or DEFAULT_VOICE
    tries = []
    error: NotUnderstoodError | None = None
    for attempt in range(repeats + 1):
        speed = voice.speed + REPEAT_SPEED_STEPS[attempt]
        relative = Path("audio") / f"{participant.id}_{trial.index:02d}_try{attempt}.wav"
        synthesize(trial.text, voice, speed, out / relative, family)
        heard = understand(read_wav(out / relative), recognizer, parser, listening_for(trial.scene, subject_start))
        transcript = heard.recognition.transcript if heard.recognition else None
        if heard.unsure is not None:  # asked back: the participant answers truthfully, in the same voice
            asked = heard.unsure.instruction
            answer = "yes" if (asked.subject, asked.reference, asked.relation) == (
                trial.subject, trial.reference, trial.relation) else "no"
            answer_path = out / relative.with_name(relative.stem + "_answer.wav")
            synthesize(answer, voice, speed, answer_path, family)
            reply = understand(read_wav(answer_path), recognizer, parser, SceneContext(answers=True), ANSWER_LIMITS)
            heard_yes = reply.recognition is not None and parser.control(reply.recognition.transcript) == "yes"
            confirmed = answer == "yes" and heard_yes
            tries.append(SpeechTry(str(relative), speed, transcript, confirmed,
                                   "" if confirmed else f"{heard.error}; answered {answer!r}, heard "
                                   f"{reply.recognition.transcript if reply.recognition else None!r}",
                                   round(heard.seconds, 3), asked_back=True, answer=answer, confirmed=confirmed))
            if heard_yes:  # "yes" heard: the assistant carries out what it asked about (a misheard "no" too)
                return asked, tuple(tries), None
            error = heard.error
            continue
        tries.append(SpeechTry(str(relative), speed, transcript, heard.ok, "" if heard.ok else str(heard.error),
                               round(heard.seconds, 3)))
        if heard.ok:
            return heard.instruction, tuple(tries), None
        error = heard.error
    return None, tuple(tries), error
